"""scripts/episode_cost.py on a tiny tower checkpoint: both rates and the message's size."""

import json
import pathlib
import subprocess
import sys

import pytest
import torch

from vlc_service import checkpoint
from vlc_service.model import Critic, ModelConfig

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.mark.slow  # a subprocess that loads torch and the tower: about 20 s
def test_it_measures_both_ways_and_the_episode_message(tmp_path):
    torch.manual_seed(0)
    tower = ModelConfig(image_encoder="efficientnet-lite0", text_encoder="hashed", text_dim=16,
                        width=32, heads=2)  # fmt: skip
    checkpoint.save(tmp_path / "ckpt", Critic(tower), extra={"render": {"camera": "corner", "width": 32, "height": 32}})
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "episode_cost.py"), str(tmp_path / "ckpt"),
                           "--steps", "12", "--repeats", "1"], capture_output=True, text=True, timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["ms_per_step_plain"] > 0 and result["ms_per_step_keeping"] > 0
    assert result["episode_bytes"] > 12 * 1280 * 2  # 12 frames of 1280 float16 features, and the rest
    assert result["relabel_bytes_per_episode"] >= 12 * 4  # 12 float32 scores, and the episode's ids
    assert result["rescore_ms_per_episode"] > 0 and result["relabel_apply_ms_per_episode"] > 0
