"""scripts/matmul_rate.py runs and reports a positive rate for each variant."""

import json
import pathlib
import subprocess
import sys

import pytest

SCRIPT = pathlib.Path(__file__).parents[2] / "scripts" / "matmul_rate.py"


@pytest.mark.slow  # a fresh interpreter that imports torch: about 10 s of the quick tier
def test_it_reports_a_rate_for_torch_float32_bfloat16_and_numpy():
    run = subprocess.run([sys.executable, str(SCRIPT), "--rows", "8", "--size", "16", "--repeats", "10"],
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert run.returncode == 0, run.stderr
    rates = json.loads(run.stdout.strip().splitlines()[-1])
    assert set(rates) == {"torch float32", "torch bfloat16", "numpy float32"} and min(rates.values()) > 0
