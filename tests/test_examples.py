"""examples/: the single-file SAC runs as a user runs it, in its own process, against a real server."""

import math
import os
import pathlib
import subprocess
import sys

import pytest

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"


@pytest.mark.slow  # a real SAC process for 300 steps against the server (about half a minute)
def test_the_single_file_sac_trains_on_the_critics_rewards_over_the_bus(serve, kit, endpoint):
    """300 steps cannot show learning; they show the loop a user copies: episodes that end, each
    with a return made of the rewards vlc/<task> got from the served critic, SAC updating."""
    serve(kit.tiny_model(), server_id="example-sac")
    argv = [sys.executable, str(EXAMPLES / "sac_single_file.py"), "--connect", endpoint, "--namespace", kit.NS,
            "--total-steps", "300", "--learning-starts", "100", "--episode-steps", "100", "--batch-size", "32"]  # fmt: skip
    done = subprocess.run(argv, capture_output=True, text=True, timeout=300, env={**os.environ, "MUJOCO_GL": "egl"})
    assert done.returncode == 0, done.stderr[-3000:]
    lines = [line for line in done.stdout.splitlines() if line.startswith("step ")]
    assert [line.split()[3] for line in lines] == ["1", "2", "3"]  # three 100-step episodes, each printed
    returns = [float(line.split()[5]) for line in lines]  # "step N: episode K return R success S"
    assert all(math.isfinite(r) for r in returns) and any(r != 0.0 for r in returns)  # the critic's rewards arrived
