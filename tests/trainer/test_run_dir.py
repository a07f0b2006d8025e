"""vlc-train's run directory on a tiny random critic: what each validation keeps, and resuming."""

import dataclasses
import json
import math

import numpy as np
import pytest
import torch

from vlc_service import checkpoint
from vlc_service.model import Critic, ModelConfig
from vlc_trainer.run_dir import Saver, resume


def saver(out, critic=None, best=math.inf):
    critic = critic or Critic(ModelConfig.tiny())
    optimizer = torch.optim.AdamW(critic.parameters())
    return Saver(
        out,
        critic,
        optimizer,
        np.random.default_rng(0),
        best,
        {"captions": ["c"], "render": {"width": 32, "height": 32}},
        {"seed": 0},
        None,
    )


def losses(value):
    return {"loss": torch.tensor(value)}


def test_best_moves_only_when_validation_improves_and_last_always(tmp_path):
    keep = saver(tmp_path)
    for step, score in ((2, 0.9), (4, 1.2), (6, 0.5)):
        keep.save(step, losses(float(step)), {"val_video_to_text": score})
    assert checkpoint.read_config(tmp_path / "best").selected["step"] == 6
    assert checkpoint.read_config(tmp_path / "last").last["step"] == 6
    keep.save(8, losses(8.0), {"val_video_to_text": 0.7})
    assert checkpoint.read_config(tmp_path / "best").selected["step"] == 6  # 0.7 is no better than 0.5
    assert keep.best == 0.5
    lines = [json.loads(line) for line in (tmp_path / "history.jsonl").read_text().splitlines()]
    assert [e["step"] for e in lines] == [e["step"] for e in keep.history] == [2, 4, 6, 8]


def test_without_held_out_successes_the_latest_is_kept(tmp_path):
    keep = saver(tmp_path, best=0.1)
    keep.save(2, losses(1.0), {"val_video_to_text": float("nan")})
    assert checkpoint.read_config(tmp_path / "best").selected["step"] == 2
    assert keep.best == 0.1


def test_resume_restores_the_step_the_best_score_and_the_weights(tmp_path):
    assert resume(tmp_path / "last", Critic(ModelConfig.tiny()), None, None, "cpu") == (0, math.inf)  # nothing yet
    torch.manual_seed(0)
    trained = Critic(ModelConfig.tiny())
    saver(tmp_path, trained).save(4, losses(1.0), {"val_video_to_text": 0.3})
    torch.manual_seed(1)
    fresh = Critic(ModelConfig.tiny())
    optimizer = torch.optim.AdamW(fresh.parameters())
    assert resume(tmp_path / "last", fresh, optimizer, np.random.default_rng(5), "cpu") == (4, 0.3)
    weights = trained.state_dict()
    assert all(torch.equal(value, weights[name]) for name, value in fresh.state_dict().items())


def test_resume_refuses_another_model_config(tmp_path):
    saver(tmp_path).save(2, losses(1.0), {"val_video_to_text": 0.3})
    other = Critic(dataclasses.replace(ModelConfig.tiny(), width=16))
    with pytest.raises(ValueError, match="another model config"):
        resume(tmp_path / "last", other, torch.optim.AdamW(other.parameters()), np.random.default_rng(0), "cpu")
