"""scripts/device-serve.sh, the GPU machine's serving and training figures: its CPU dry run end
to end, and its clear refusals. The GPU run itself needs a lent device (mocked nowhere: it is not
run here)."""

import json
import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "device-serve.sh"


def device_serve(*argv, **env):
    return subprocess.run(["bash", str(SCRIPT), *argv], capture_output=True, text=True, timeout=600,
                          env={**os.environ, **env}, cwd=ROOT)  # fmt: skip


def test_a_missing_mode_or_missing_wheels_is_refused_clearly(tmp_path):
    usage = device_serve()
    assert usage.returncode == 2 and "usage: bash scripts/device-serve.sh run|dry-run" in usage.stderr
    no_wheels = device_serve("run", WHEELS=str(tmp_path / "none"), OUT=str(tmp_path / "out"))
    assert no_wheels.returncode == 2 and "no wheels in" in no_wheels.stderr and "make device-wheels" in no_wheels.stderr


@pytest.mark.slow
def test_the_dry_run_measures_serving_and_training_with_a_real_server_and_returns_its_files(tmp_path):
    out = tmp_path / "out"
    done = device_serve("dry-run", OUT=str(out), VARIANTS="trace:fp32 eager:fp32", ACTORS="1 2", STEPS="30")
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert sorted(p.name for p in out.iterdir()) == [
        "bench.log", "env.txt", "serve-eager-fp32.json", "serve-trace-fp32.json", "train.json"]  # fmt: skip
    for variant in ("trace", "eager"):
        serve = json.loads((out / f"serve-{variant}-fp32.json").read_text())
        assert serve["device"] == "cpu" and serve["graph"] == variant and serve["actor_processes"] == 2
        assert [row["actors"] for row in serve["rows"]] == [1, 2]
        assert all(row["bus_steps_per_s"] > 0 and row["reencode_steps_per_s"] > 0 for row in serve["rows"])
    train = json.loads((out / "train.json").read_text())
    assert train["device"] == "cpu" and train["text_encoder"] == "hashed" and train["rows"][0]["clips_per_s"] > 0
    log = (out / "bench.log").read_text()
    assert "serve trace:fp32: exit 0" in log and "serve eager:fp32: exit 0" in log and "train: exit 0" in log
    assert "DEVICE=cpu" in (out / "env.txt").read_text()


def test_a_spent_budget_skips_what_is_left_and_says_so(tmp_path):
    out = tmp_path / "out"
    done = device_serve("dry-run", OUT=str(out), BUDGET_S="20")
    assert done.returncode == 0, done.stderr[-2000:]
    log = (out / "bench.log").read_text()
    assert "train skipped" in log and "serve trace:fp32 skipped" in log
