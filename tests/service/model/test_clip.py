"""The CLIP backbone on a tiny random CLIP written to a local directory (nothing downloaded)."""

import json
import string

import pytest
import torch
from transformers import CLIPConfig, CLIPModel, CLIPTokenizer

from vlc_service import checkpoint
from vlc_service.model import Critic, ModelConfig, window


@pytest.fixture(scope="module")
def clip_dir(tmp_path_factory):
    path = tmp_path_factory.mktemp("tiny-clip")
    vocab = {"<|startoftext|>": 0, "<|endoftext|>": 1}
    for c in string.ascii_lowercase + string.digits:
        vocab[c], vocab[c + "</w>"] = len(vocab), len(vocab) + 1
    (path / "vocab.json").write_text(json.dumps(vocab))
    (path / "merges.txt").write_text("#version: 0.2\n")
    CLIPTokenizer(str(path / "vocab.json"), str(path / "merges.txt")).save_pretrained(path)
    text = dict(hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=2,
                vocab_size=len(vocab), max_position_embeddings=77, bos_token_id=0, eos_token_id=1, pad_token_id=1)  # fmt: skip
    vision = dict(
        hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=2, image_size=32, patch_size=8
    )
    torch.manual_seed(0)
    CLIPModel(CLIPConfig(text_config=text, vision_config=vision, projection_dim=16)).save_pretrained(path)
    return path


@pytest.fixture(scope="module")
def config(clip_dir):
    return ModelConfig(image_encoder="clip", text_encoder="clip", clip_path=str(clip_dir), width=32, heads=2)


def test_clip_critic_shapes_causality_and_streaming(config):
    model = Critic(config).eval()
    videos, captions = model.fake_batch(2, frames=12, size=48)  # CLIP resizes to its own 32 px
    with torch.no_grad():
        scores = model(videos, captions)
        assert scores.shape == (2, 12)
        changed = videos.clone()
        changed[:, 6:] = 0
        torch.testing.assert_close(model(changed, captions)[:, :6], scores[:, :6])
        feats = model.encode_frames(videos[0])  # (12, W), frames one by one below
        one_by_one = torch.cat([model.encode_frames(videos[0, t : t + 1]) for t in range(12)])
        torch.testing.assert_close(feats, one_by_one, rtol=1e-4, atol=1e-5)
        text = model.encode_text(captions[:1])
        streamed = model.score(text, feats[window(11, 12)][None])[0, -1]
        torch.testing.assert_close(streamed, scores[0, -1], rtol=1e-4, atol=1e-5)


def test_clip_checkpoint_round_trip(config, tmp_path):
    model = Critic(config).eval()
    with torch.no_grad():
        model.clip.image_proj.bias += 0.5  # differ from the CLIP directory's own weights
    checkpoint.save(tmp_path / "ckpt", model, extra={"render": {"width": 48, "height": 48}})
    loaded, _ = checkpoint.load(tmp_path / "ckpt")
    videos, captions = model.fake_batch(1, size=48)
    with torch.no_grad():
        torch.testing.assert_close(loaded(videos, captions), model(videos, captions))


def test_clip_needs_a_local_directory(tmp_path):
    with pytest.raises(ValueError, match="need --model.clip-path"):
        ModelConfig(image_encoder="clip")
    with pytest.raises(ValueError, match="is not a local CLIP directory"):
        Critic(ModelConfig(image_encoder="clip", clip_path=str(tmp_path), width=32, heads=2))
