import shutil

import pytest

from vlc_trainer.datagen.cli import Args, main

# Tiny but real: two tasks, real Meta-World physics, real EGL rendering at 32 px, without
# multisampling (half a frame's cost on llvmpipe; what it changes is tested in tests/client/sim).
TINY = dict(
    tasks="reach-v3,drawer-open-v3", successes=1, failures=1, stopped=1,
    max_steps=120, resolution=32, multisample=0, workers=1, progress=False,
)  # fmt: skip


def _tiny_args(out, **overrides):
    return Args(out=out, **{**TINY, **overrides})


@pytest.fixture(scope="session")
def tiny_args():
    """`tiny_args(out, **overrides)`: datagen Args for a tiny real run."""
    return _tiny_args


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    """A dataset made once per session; copy it (`dataset_copy`) before changing it."""
    out = tmp_path_factory.mktemp("data") / "tiny"
    summary = main(_tiny_args(out))
    assert summary["written"] == 6
    return out


@pytest.fixture
def dataset_copy(tiny_dataset, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(tiny_dataset, out)
    return out
