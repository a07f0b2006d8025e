"""scripts/harden_curve.py draws a hardening lineage from `vlc-bench optimize` summaries and vlc-eval JSONs."""

import json
import pathlib
import subprocess
import sys

SCRIPT = pathlib.Path(__file__).parents[2] / "scripts" / "harden_curve.py"


def critic(success, below, pairs=26, version="vlc-000000000000"):
    row = {"pairs": pairs, "success_at_optimum": success, "success_at_optimum_ci95": [success / 2, success],
           "exploit_below_1": below, "exploit_below_1_ci95": [0.0, below], "critic+sparse_success": 0.6,
           "critic+sparse_success_ci95": [0.4, 0.8]}  # fmt: skip
    return {"set": "in-domain", "model_version": version, "by_budget": {"80": row}}


def run(*argv):
    return subprocess.run([sys.executable, str(SCRIPT), *argv], capture_output=True, text=True)


def test_the_lineage_table_and_figure_with_offline_selection(tmp_path):
    summary = tmp_path / "summary.json"
    sparse = {"set": "in-domain", "by_budget": {"80": {"pairs": 26, "sparse_success": 0.58}}}
    summary.write_text(json.dumps({"budget": 80, "critics": {
        "start": critic(0.08, 0.12, version="vlc-aaaaaaaaaaaa"), "next": critic(0.5, 0.4), "sparse": sparse}}))  # fmt: skip
    offline = tmp_path / "eval.json"
    offline.write_text(json.dumps({"mean": {"selection": 0.91}, "ci95": {"selection": [0.89, 0.93]}}))
    figure = tmp_path / "curve.png"
    done = run("--summary", str(summary), "--critic", "start=before", "--critic", "next=round 1",
               "--sparse", "sparse", "--offline", f"before={offline}", "--out", str(figure))  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert (
        "| before | 8% [4%, 8%] | 12% [0%, 12%] | 60% [40%, 80%] | 91% [89%, 93%] | vlc-aaaaaaaaaaaa |" in done.stdout
    )
    assert "| round 1 | 50% [25%, 50%] | 40% [0%, 40%] | 60% [40%, 80%] | n/a |" in done.stdout  # no vlc-eval given
    assert figure.stat().st_size > 1000


def test_critics_searched_on_other_pairs_are_refused(tmp_path):
    summary = tmp_path / "summary.json"
    summary.write_text(json.dumps({"budget": 80, "critics": {"a": critic(0.1, 0.1), "b": critic(0.2, 0.2, pairs=9)}}))
    done = run("--summary", str(summary), "--critic", "a", "--critic", "b", "--out", str(tmp_path / "x.png"))
    assert done.returncode != 0 and "different pairs" in done.stderr
    missing = run("--summary", str(summary), "--critic", "a", "--critic", "nobody", "--out", str(tmp_path / "x.png"))
    assert missing.returncode != 0 and "nobody" in missing.stderr
    no_eval = run("--summary", str(summary), "--critic", "a", "--offline", f"a={tmp_path / 'none.json'}",
                  "--out", str(tmp_path / "x.png"))  # fmt: skip
    assert no_eval.returncode != 0 and "none.json" in no_eval.stderr
    no_budget = run("--summary", str(summary), "--critic", "a", "--budget", "32", "--out", str(tmp_path / "x.png"))
    assert no_budget.returncode != 0 and "32 plans" in no_budget.stderr
