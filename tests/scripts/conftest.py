"""Fixtures of the script tests: a script of scripts/ run as a real bash subprocess."""

import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture
def bash_script():
    """bash_script(name, *argv, **env): scripts/<name> run from the repository root, env added to ours."""

    def run(name: str, *argv: str, **env: str) -> subprocess.CompletedProcess:
        return subprocess.run(["bash", str(ROOT / "scripts" / name), *argv], capture_output=True, text=True,
                              timeout=600, env={**os.environ, **env}, cwd=ROOT)  # fmt: skip

    return run
