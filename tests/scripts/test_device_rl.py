"""scripts/device-rl.sh, the GPU machine's RL comparison: its CPU dry run end to end, and its
clear refusals. The GPU run itself needs a lent device (mocked nowhere: it is not run here)."""

import functools
import json

import pytest

TINY = ["--learning-starts", "100", "--episode-steps", "50", "--eval-every", "100", "--eval-episodes", "1",
        "--sac.hidden", "32", "32", "--sac.batch-size", "32"]  # fmt: skip


@pytest.fixture
def device_rl(bash_script):
    return functools.partial(bash_script, "device-rl.sh")


def test_a_missing_mode_or_missing_wheels_or_a_skipped_stage_is_refused_clearly(device_rl, tmp_path):
    usage = device_rl()
    assert usage.returncode == 2 and "usage: bash scripts/device-rl.sh stage|run|dry-run" in usage.stderr
    no_wheels = device_rl("stage", WHEELS=str(tmp_path / "none"), SITE=str(tmp_path / "site"))
    assert no_wheels.returncode == 2 and "no wheels in" in no_wheels.stderr and "make device-wheels" in no_wheels.stderr
    skipped = device_rl("run", SITE=str(tmp_path / "site"), OUT=str(tmp_path / "out"))
    assert skipped.returncode == 2 and "run 'stage' again" in skipped.stderr


@pytest.mark.slow
def test_the_dry_run_runs_the_bench_with_a_real_server_and_returns_its_few_files(device_rl, tmp_path):
    out = tmp_path / "out"
    done = device_rl("dry-run", *TINY, OUT=str(out), STEPS="200", SEEDS="1", PARALLEL="2", TASKS="reach-v3",
                     HELD_OUT="", REWARDS="vlc sparse")  # fmt: skip
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert sorted(p.name for p in out.iterdir()) == [
        "bench-rl-gpu.json", "bench.log", "curves.png", "env.txt", "results.json"]  # fmt: skip
    summary = json.loads((out / "bench-rl-gpu.json").read_text())
    rows = summary["tasks"]["reach-v3"]["rewards"]
    assert summary["steps"] == 200 and rows["vlc"]["seeds"] == 1 and rows["sparse"]["seeds"] == 1
    assert "DEVICE=cpu" in (out / "env.txt").read_text()
    assert "done reach-v3 / vlc / seed 0: exit 0" in (out / "bench.log").read_text()
