"""scripts/plan_space_reach.py: a dense-reward search per scene in real Meta-World, one JSON line each."""

import json
import os
import pathlib
import subprocess
import sys

SCRIPT = [sys.executable, str(pathlib.Path(__file__).parents[2] / "scripts" / "plan_space_reach.py")]


def test_each_scene_gets_a_line_and_the_last_line_counts_what_the_space_reached():
    run = subprocess.run([*SCRIPT, "--plan-space", "waypoints", "--segments", "1", "--hold", "40", "--population", "4",
                          "--generations", "1", "--scenes", "2", "--tasks", "reach-v3"],
                         capture_output=True, text=True, timeout=300, env={**os.environ, "MUJOCO_GL": "egl"})  # fmt: skip
    assert run.returncode == 0, run.stderr[-2000:]
    *scenes, summary = (json.loads(line) for line in run.stdout.splitlines())
    assert [(s["task"], s["scene"]) for s in scenes] == [("reach-v3", 0), ("reach-v3", 1)]
    assert all(s["dense_return"] > 0 and (s["any_plan_succeeds"] or not s["best_succeeds"]) for s in scenes)
    assert summary["plan_space"] == "waypoints 1 x 40" and summary["plans"] == 4 and summary["pairs"] == 2
    assert summary["dense_optimum_succeeds"] == sum(s["best_succeeds"] for s in scenes)
