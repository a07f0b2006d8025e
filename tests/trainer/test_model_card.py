import json

import torch

from vlc_service import checkpoint
from vlc_service.model import Critic, ModelConfig
from vlc_trainer.model_card import card


def test_card_quotes_the_measured_files(tmp_path):
    torch.manual_seed(0)
    extra = {"render": {"camera": "corner", "width": 32, "height": 32, "shadows": False}, "tasks": ["reach-v3"],
             "selected": {"step": 40, "val_video_to_text": 0.5, "val_r1": 0.75}}  # fmt: skip
    version = checkpoint.save(tmp_path / "m", Critic(ModelConfig.tiny()), extra=extra)
    (tmp_path / "m" / "eval-mw10.md").write_text("| metric | critic |\n|---|---|\n| selection | 87% |")
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "train.json").write_text(json.dumps({"steps": 50, "wall_s": 12.5, "clips_per_s": 30.0}))
    text = card(tmp_path / "m", tmp_path / "run", "make model", "Falls short of the hard target.")
    assert version in text and "step 40 of 50" in text and "| selection | 87% |" in text
    assert "30.0 clips/s" in text and "Falls short" in text and "camera `corner`, 32x32" in text


def test_main_writes_the_card_beside_the_checkpoint(tmp_path):
    from vlc_trainer.model_card import Args, main

    checkpoint.save(tmp_path / "m", Critic(ModelConfig.tiny()), extra={"render": {"width": 32, "height": 32}})
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "train.json").write_text(json.dumps({"steps": 5, "wall_s": 1.0, "clips_per_s": 3.0}))
    main(Args(tmp_path / "m", run=tmp_path / "run", recipe="make model"))
    assert "make model" in (tmp_path / "m" / "README.md").read_text()
