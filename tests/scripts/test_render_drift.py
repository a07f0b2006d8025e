"""scripts/render_drift.py: the same states rendered twice, scored by the shipped critic."""

import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).parents[2]
SCRIPT = [sys.executable, str(ROOT / "scripts" / "render_drift.py"), str(ROOT / "models" / "vlc-mw50")]


def rows(stdout: str) -> list[dict[str, str]]:
    return [dict(f.split("=", 1) for f in line.split()) for line in stdout.splitlines() if line.startswith("task=")]


@pytest.mark.slow
def test_an_unchanged_spec_scores_the_same_and_multisampling_off_does_not():
    same = subprocess.run([*SCRIPT, "--tasks", "reach-v3", "--steps", "8", "--change", "multisample=4"],
                          capture_output=True, text=True, timeout=240)  # fmt: skip
    assert same.returncode == 0, same.stderr
    assert [r["policy"] for r in rows(same.stdout)] == ["expert", "noisy"]
    for row in rows(same.stdout):
        assert float(row["pixel_diff"]) == 0 and float(row["diff_over_range"]) == 0
    off = subprocess.run([*SCRIPT, "--tasks", "reach-v3", "--steps", "8"], capture_output=True, text=True, timeout=240)
    assert off.returncode == 0, off.stderr
    for row in rows(off.stdout):
        assert float(row["pixel_diff"]) > 0.5 and float(row["diff_over_range"]) > 0
    assert "median correlation:" in off.stdout


def test_a_change_the_spec_refuses_is_a_clear_error():
    bad = subprocess.run([*SCRIPT, "--change", "multisample=3"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "multisample" in bad.stderr and "Traceback" not in bad.stderr
