"""Every command answers --help and a bad argument before loading torch or the simulator.

The speed itself is measured by `vlc-bench help` (BENCHMARKS.md), not here: this machine is
shared. What can be checked without a clock is the cause of slow help: a heavy import made
before the arguments are parsed.
"""

import pathlib
import subprocess
import sys

import pytest
import tomllib

ROOT = pathlib.Path(__file__).resolve().parents[1]
HEAVY = ("torch", "torchvision", "mujoco", "metaworld", "rerun", "matplotlib", "scipy", "safetensors", "av", "imageio")
CHECK = """
import importlib, sys
module, function = sys.argv[1].split(":")
codes = []
for argv in (["--help"], ["--no-such-option"]):
    sys.argv = ["cmd", *argv]
    try:
        getattr(importlib.import_module(module), function)()
    except SystemExit as done:
        codes.append(done.code)
print(codes, sorted(m for m in {HEAVY} if m in sys.modules))
"""


def commands() -> dict[str, str]:
    found = {}
    for package in ("client", "service", "trainer"):
        found |= tomllib.loads((ROOT / package / "pyproject.toml").read_text())["project"]["scripts"]
    return found


def test_every_command_is_listed():
    assert set(commands()) == {"vlc-server", "vlc-router", "vlc-actor", "vlc-record", "vlc-loop", "vlc-harden", "vlc-datagen", "vlc-features",
                               "vlc-train", "vlc-eval", "vlc-bench", "vlc-score"}  # fmt: skip


@pytest.mark.parametrize("name", sorted(commands()))
def test_help_and_a_bad_argument_load_nothing_heavy(name):
    done = subprocess.run([sys.executable, "-c", CHECK.replace("{HEAVY}", repr(HEAVY)), commands()[name]],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().splitlines()[-1] == "[0, 2] []", done.stdout[-500:]
