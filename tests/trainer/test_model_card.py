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


def test_a_hardened_critic_s_card_shows_its_rounds_and_caption_gate_and_the_shipped_train_summary(tmp_path):
    loop = {"by": "vlc-harden", "from": "vlc-base", "round": 2,
            "caption_gate": {"margin": 0.1, "reverted": ["Press a handle down"]}}  # fmt: skip
    extra = {"render": {"width": 32, "height": 32}, "tasks": ["reach-v3"], "loop": loop,
             "selected": {"step": 40, "val_video_to_text": 0.5, "val_r1": 0.75}}  # fmt: skip
    checkpoint.save(tmp_path / "m", Critic(ModelConfig.tiny()), extra=extra)
    (tmp_path / "m" / "train.json").write_text(json.dumps({"steps": 50, "wall_s": 12.5, "clips_per_s": 30.0}))
    (tmp_path / "m" / "hardening").mkdir()
    rounds = [{"round": 0, "version": "vlc-base"},
              {"round": 1, "served": "vlc-base", "pairs": 18, "exploit_below_1": 0.0556, "exploit_ratio_median": 1.43,
               "mined_negatives": 119, "mined_positives": 64, "mined_experts": 18, "gate_selection": 0.883,
               "reference_gate_selection": 0.894, "round_s": 2533.0}]  # fmt: skip
    (tmp_path / "m" / "hardening" / "rounds.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rounds))
    figures = {"Press a handle down": {"start": {"selection": float("nan"), "voc_success": 0.42},
                                       "tuned": {"selection": float("nan"), "voc_success": -0.18}},
               "Open a drawer": {"start": {"selection": 1.0, "voc_success": 0.97},
                                 "tuned": {"selection": 1.0, "voc_success": 0.96}}}  # fmt: skip
    (tmp_path / "m" / "hardening" / "caption-gate.json").write_text(json.dumps({"figures": figures}))
    text = card(tmp_path / "m", tmp_path / "no-run", "make model-hardened", "")
    assert "step 40 of 50" in text and "30.0 clips/s" in text  # train.json beside the model: the run is gone
    assert "width 32, then hardened against its own optimum (Hardening, below)." in text
    assert "Started from `vlc-base`" in text and "2 rounds of `vlc-harden`" in text
    assert "| 1 | `vlc-base` | 6% of 18 (1.43) | 119 / 64 / 18 | 88% (89%) | 2533.0 s |" in text
    assert "| Press a handle down | 0.42 / -0.18 | n/a / n/a | put back |" in text
    assert "| Open a drawer | 0.97 / 0.96 | 100% / 100% | kept |" in text


def test_an_unhardened_critic_s_card_has_no_hardening_section(tmp_path):
    checkpoint.save(tmp_path / "m", Critic(ModelConfig.tiny()), extra={"render": {"width": 32, "height": 32}})
    assert "## Hardening" not in card(tmp_path / "m", tmp_path / "run", "make model", "")
