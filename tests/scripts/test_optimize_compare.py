"""scripts/optimize_compare.py puts critics of one `vlc-bench optimize` summary side by side."""

import json
import pathlib
import subprocess
import sys

SCRIPT = pathlib.Path(__file__).parents[2] / "scripts" / "optimize_compare.py"


def critic(success, below, per_task):
    row = {"pairs": 4, "success_at_optimum": success, "success_at_optimum_ci95": [0.0, 1.0],
           "exploit_below_1": below, "exploit_ratio": 1.3, "dense_return_at_optimum": 120.0, "per_task": per_task}  # fmt: skip
    return {"set": "in-domain", "by_budget": {"32": row, "80": row}}


def test_two_critics_at_every_shared_budget_and_per_task(tmp_path):
    summary = tmp_path / "summary.json"
    before = critic(0.25, 0.0, {"door-close-v3": {"pairs": 2, "success_at_optimum": 0.5, "exploit_below_1": 0.0}})
    after = critic(0.75, 0.5, {"door-close-v3": {"pairs": 2, "success_at_optimum": 1.0, "exploit_below_1": 0.5},
                               "plate-slide-v3": {"pairs": 1, "success_at_optimum": 0.0}})  # fmt: skip
    summary.write_text(json.dumps({"budget": 80, "critics": {"before": before, "after": after}}))
    done = subprocess.run([sys.executable, str(SCRIPT), str(summary), "before", "after"], capture_output=True,
                          text=True, check=True)  # fmt: skip
    out = done.stdout
    assert "### 32 plans per objective" in out and "### 80 plans per objective" in out
    assert (
        "| before | in-domain | 4 | 25% [0%, 100%] | 0% |" in out
        and "| after | in-domain | 4 | 75% [0%, 100%] | 50% |" in out
    )
    assert "| door-close-v3 | 2 / 2 | 50% / 100% | 0% / 50% |" in out
    assert "| plate-slide-v3 | 0 / 1 | n/a / 0% |" in out  # a task only one critic had a solvable pair on
    failed = subprocess.run(
        [sys.executable, str(SCRIPT), str(summary), "before", "nobody"], capture_output=True, text=True
    )
    assert failed.returncode != 0 and "nobody" in failed.stderr
