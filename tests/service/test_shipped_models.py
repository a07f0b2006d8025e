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
    assert config.version == recorded["version"]  # a new shipped model is recorded anew, on purpose
    np.testing.assert_allclose(fixed_scores(critic, config, recorded["captions"]), recorded["scores"], atol=1e-4)


def fixed_scores(critic, config, captions: list[str]) -> np.ndarray:
    """The scores of two fixed random videos, video i under caption i: (2, 12)."""
    spec = config.render
    frames = torch.from_numpy(
        np.random.default_rng(0).integers(0, 256, (2, 12, spec.height, spec.width, 3), dtype=np.uint8)
    )  # (2, 12, H, W, 3)
    with torch.no_grad():
        return critic(frames, captions).numpy()  # (2, 12)


def test_the_hardened_vlc_mw50_scores_every_untuned_caption_as_the_critic_it_started_from():
    """Hardening tuned a few captions' own tensors only (config.json's loop): the captions it did
    not tune, or whose tensors the per-caption gate put back, score as the start's recorded scores."""
    recorded = json.loads((pathlib.Path(__file__).parent / "data" / "shipped-scores.json").read_text())["vlc-mw50"]
    before = recorded["before_hardening"]
    critic, config = checkpoint.load(MODELS / "vlc-mw50")
    own = critic.caption_parameters().values()
    tuned = {c for c, row in critic.caption_rows.items() if any(p[row].abs().sum() > 0 for p in own)}
    put_back = set(config.loop["caption_gate"]["reverted"])
    assert config.loop["from"] == before["version"] and put_back & set(before["untuned_captions"])
    assert not tuned & (set(before["untuned_captions"]) | put_back) and set(before["captions"]) <= tuned
    np.testing.assert_allclose(fixed_scores(critic, config, before["untuned_captions"]), before["untuned_scores"],
                               atol=1e-5)  # fmt: skip
    assert np.abs(fixed_scores(critic, config, before["captions"]) - np.array(before["scores"])).max() > 0.1
