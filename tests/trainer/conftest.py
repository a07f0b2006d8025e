import shutil

import pytest

from vlc_service.model import ModelConfig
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


TOWER = ModelConfig(image_encoder="efficientnet-lite0", text_encoder="hashed", text_dim=16, width=32,
                    heads=2)  # fmt: skip


@pytest.fixture(scope="session")
def tiny_tower(tiny_dataset, tmp_path_factory):
    """(a copy of the tiny dataset with cached tower features, a tiny critic on the real
    EfficientNet-Lite0 tower trained on it for 2 steps), once per session: read it, never change it."""
    from vlc_trainer.train import Args as TrainArgs
    from vlc_trainer.train import main as train

    tmp_path = tmp_path_factory.mktemp("tower")
    data = tmp_path / "data"
    shutil.copytree(tiny_dataset, data)
    run = TrainArgs(data=(data,), out=tmp_path / "train", tasks="reach-v3,drawer-open-v3", steps=2, captions_per_batch=2,
                    failures_per_batch=2, eval_every=2, val_fraction=0.3, model=TOWER, progress=False)  # fmt: skip
    train(run)
    return data, tmp_path / "train" / "best"
