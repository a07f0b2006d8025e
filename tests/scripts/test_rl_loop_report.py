"""scripts/rl_loop_report.py merges finished runs on disk with recorded finals, in vlc-bench rl's summary format."""

import json
import pathlib
import subprocess
import sys

SCRIPT = pathlib.Path(__file__).parents[2] / "scripts" / "rl_loop_report.py"


def write_run(root: pathlib.Path, name: str, rates: list[float], last_step: int = 20000) -> None:
    run_dir = root / "runs" / "rl-loop-cmp" / name
    run_dir.mkdir(parents=True)
    steps = [last_step * (i + 1) // len(rates) for i in range(len(rates))]
    lines = [{"step": s, "eval_success_rate": r} for s, r in zip(steps, rates, strict=True)]
    (run_dir / "metrics.jsonl").write_text("".join(json.dumps(x) + "\n" for x in [{"step": 1, "return": 0.0}, *lines]))


def test_disk_runs_replace_recorded_ones_and_recorded_ones_stay(tmp_path):
    (tmp_path / "docs").mkdir()
    recorded = {"door-close-v3/dense/0": {"final": 0.2, "best": 0.8, "curve": None, "source": "recorded"},
                "door-close-v3/dense/1": {"final": 0.9, "best": 0.9, "curve": None, "source": "recorded"}}  # fmt: skip
    (tmp_path / "docs" / "bench-rl-loop.json").write_text(json.dumps({"runs": recorded}))
    write_run(tmp_path, "door-close-v3-dense-1", [0.0, 0.5, 0.4])  # replaces the recorded seed 1
    write_run(tmp_path, "door-close-v3-dense-2", [0.0, 1.0], last_step=10000)  # unfinished: not counted
    write_run(tmp_path, "door-close-v3-sparse-2", [0.0, 0.0])
    run = subprocess.run([sys.executable, str(SCRIPT)], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr

    runs = json.loads((tmp_path / "docs" / "bench-rl-loop.json").read_text())["runs"]
    assert runs["door-close-v3/dense/0"] == recorded["door-close-v3/dense/0"]
    assert runs["door-close-v3/dense/1"]["final"] == 0.4 and runs["door-close-v3/dense/1"]["best"] == 0.5
    assert runs["door-close-v3/dense/1"]["curve"][-1] == [20000, 0.4]
    assert "door-close-v3/dense/2" not in runs
    rows = json.loads((tmp_path / "docs" / "bench-rl.json").read_text())["tasks"]["door-close-v3"]
    dense = rows["rewards"]["dense"]
    assert dense["seeds"] == 2 and dense["final"] == 0.3 and dense["best"] == 0.65
    assert dense["final_ci95"] == [0.0, 1.0]  # t(1) = 12.7: two seeds 0.2 apart span everything
    assert rows["rewards"]["sparse"]["final_ci95"] == [0.0, 0.0] and rows["sparse_final"] == 0.0
    assert "vlc-loop" not in rows["rewards"]  # no run of it anywhere
    assert (tmp_path / "docs" / "bench-rl-loop-all-seeds.png").stat().st_size > 0
    assert "| door-close-v3 (vlc-mw50, None) |" in run.stdout
