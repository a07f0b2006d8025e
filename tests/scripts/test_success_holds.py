"""scripts/success_holds.py: whether a success holds after it is reached, physics only."""

import json
import os
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).parents[2]
SCRIPT = [sys.executable, str(ROOT / "scripts" / "success_holds.py")]


def test_the_expert_lets_coffee_buttons_success_go_and_a_still_arm_holds_it(tmp_path):
    out = tmp_path / "holds.json"
    done = subprocess.run([*SCRIPT, "--tasks", "coffee-button-v3", "--policies", "expert", "still", "--episodes", "2",
                           "--steps", "80", "--out", str(out)], capture_output=True, text=True, timeout=240,
                          env={**os.environ, "MUJOCO_GL": "egl"})  # fmt: skip
    assert done.returncode == 0, done.stderr
    rows = json.loads(out.read_text())
    expert, still = rows["coffee-button-v3/0/expert"], rows["coffee-button-v3/0/still"]
    assert expert["successes"] == still["successes"] == 2  # the same scenes, the same actions up to the success
    assert expert["first_success"] == still["first_success"]
    assert still["held_share"] == 1.0 and still["success_at_end"] == 1.0  # the button stays pressed under a still arm
    assert expert["held_share"] < 0.5 and expert["success_at_end"] == 0.0  # the expert's own moves let it go
    assert "| coffee-button-v3 | 0 | still | 2/2 | 100% | 100% |" in done.stdout


def test_a_policy_without_its_run_is_a_clear_error(tmp_path):
    done = subprocess.run([*SCRIPT, "--tasks", "reach-v3", "--policies", "sparse", "--runs", str(tmp_path),
                           "--episodes", "1", "--steps", "5"], capture_output=True, text=True, timeout=240)  # fmt: skip
    assert done.returncode != 0 and "no policy.safetensors" in done.stderr and "Traceback" not in done.stderr
    done = subprocess.run([*SCRIPT, "--tasks", "nope-v3"], capture_output=True, text=True, timeout=240)
    assert done.returncode != 0 and "unknown Meta-World v3 task" in done.stderr and "Traceback" not in done.stderr
