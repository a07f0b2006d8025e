"""scripts/mine_policies.py: policies' episodes on fresh scenes into vlc-harden's mined set."""

import json
import os
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).parents[2]
SCRIPT = [sys.executable, str(ROOT / "scripts" / "mine_policies.py"), "--checkpoint", str(ROOT / "models" / "vlc-mw50")]


@pytest.mark.slow
def test_a_held_success_is_mined_as_a_positive_a_success_let_go_is_not_and_a_rerun_adds_nothing(tmp_path):
    argv = [*SCRIPT, "--tasks", "coffee-button-v3", "--policies", "still", "expert", "--scenes", "1", "--steps", "80",
            "--out", str(tmp_path)]  # fmt: skip
    env = {**os.environ, "MUJOCO_GL": "egl"}
    done = subprocess.run(argv, capture_output=True, text=True, timeout=300, env=env)
    assert done.returncode == 0, done.stderr
    assert "| coffee-button-v3/still | 1 | 0 | 0 |" in done.stdout  # the still arm holds the pressed button
    assert "| coffee-button-v3/expert | 0 | 0 | 1 |" in done.stdout  # the expert lets it go: left out
    (record,) = [json.loads(line) for line in (tmp_path / "mined" / "manifest.jsonl").read_text().splitlines()]
    assert record["policy"] == "mined-positive" and record["success"] and record["n_frames"] == 21  # 80 steps / 4 + 1
    assert 0 < record["first_success_step"] < 21 and record["source"].endswith("still-0/30000/0")
    with open(tmp_path / "mined" / record["file"], "rb") as f:
        assert len(f.read()) > 0
    again = subprocess.run(argv, capture_output=True, text=True, timeout=300, env=env)
    assert again.returncode == 0 and '"mined": 1' in again.stdout  # the same episodes are not added twice


@pytest.mark.slow  # three subprocesses that each import torch and Meta-World: 46 s of make test's quick tier
def test_a_trained_policy_without_its_run_is_a_clear_error(tmp_path):
    done = subprocess.run([*SCRIPT, "--tasks", "reach-v3", "--policies", "dense", "--runs", str(tmp_path),
                           "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=300)  # fmt: skip
    assert done.returncode != 0 and "no policy.safetensors" in done.stderr and "Traceback" not in done.stderr
    for bad, said in ((["--tasks", "nope-v3"], "unknown Meta-World v3 task"),
                      (["--tasks", "reach-v3", "--checkpoint", str(tmp_path)], "is not a checkpoint")):  # fmt: skip
        done = subprocess.run([*SCRIPT, *bad, "--out", str(tmp_path / "out")], capture_output=True, text=True,
                              timeout=300)  # fmt: skip
        assert done.returncode != 0 and said in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "out").exists()  # nothing written
