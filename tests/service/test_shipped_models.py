"""The checkpoints in models/ load, match their recorded version, and score a real frame."""

import json
import pathlib

import numpy as np
import pytest
import torch

from vlc_service import checkpoint

MODELS = pathlib.Path(__file__).resolve().parents[2] / "models"


@pytest.mark.parametrize("name, tasks", [("vlc-mw50", 50), ("vlc-mw40", 40)])
def test_shipped_checkpoint(name, tasks):
    critic, config = checkpoint.load(MODELS / name)
    assert config.version == checkpoint.version_of(MODELS / name / "model.safetensors")
    assert len(config.tasks) == tasks and (MODELS / name / "README.md").exists()
    spec = config.render
    assert (spec.width, spec.height) == (96, 96)
    frames = torch.from_numpy(
        np.random.default_rng(0).integers(0, 256, (1, 12, spec.height, spec.width, 3), dtype=np.uint8)
    )
    with torch.no_grad():
        scores = critic(frames, ["Open a drawer"])
    assert scores.shape == (1, 12) and torch.isfinite(scores).all()


@pytest.mark.parametrize("name", ["vlc-mw50", "vlc-mw40"])
def test_shipped_checkpoint_scores_as_recorded(name):
    """The scores the shipped checkpoints gave fixed frames when they were made (data/shipped-scores.json,
    recorded before the config owner and the retired flags): a refactor must not move them."""
    recorded = json.loads((pathlib.Path(__file__).parent / "data" / "shipped-scores.json").read_text())[name]
    critic, config = checkpoint.load(MODELS / name)
    spec = config.render
    frames = torch.from_numpy(
        np.random.default_rng(0).integers(0, 256, (2, 12, spec.height, spec.width, 3), dtype=np.uint8)
    )  # (2, 12, H, W, 3)
    with torch.no_grad():
        scores = critic(frames, recorded["captions"])  # (2, 12): video i under caption i
    np.testing.assert_allclose(scores.numpy(), np.array(recorded["scores"]), atol=1e-4)
