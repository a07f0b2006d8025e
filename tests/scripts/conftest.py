"""Fixtures of the script tests: a script of scripts/ run as a real bash subprocess."""

import importlib.util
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


@pytest.fixture
def script_module():
    """script_module(name): scripts/<name>.py loaded as a module, for the tests that call its functions in process."""

    def load(name: str):
        spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    return load
