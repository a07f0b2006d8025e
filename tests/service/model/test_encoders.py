import torch

from vlc_service.model import Critic, ModelConfig
from vlc_service.model.encoders import minilm


def test_pretrained_minilm_loads_offline_from_its_package():
    encoder = minilm()
    emb = encoder(["Open a drawer", "Push and close a drawer", "Open a drawer"])
    assert emb.shape == (3, 384)
    torch.testing.assert_close(emb.norm(dim=-1), torch.ones(3))
    torch.testing.assert_close(emb[0], emb[2])
    # Related captions sit closer than unrelated ones: it is the pretrained model, not noise.
    far = encoder(["Dunk the basketball into the basket"])[0]
    assert emb[0] @ emb[1] > emb[0] @ far


def test_default_critic_keeps_minilm_out_of_its_weights():
    model = Critic(ModelConfig(cnn_channels=(8,), width=32, heads=2))
    assert not any(k.startswith(("hashed_text", "model.")) for k in model.state_dict())
    assert model.encode_text(["Reach a goal position"]).shape == (1, 32)


def small_config(**kw):
    return ModelConfig(cnn_channels=(8,), width=32, heads=2, **kw)


def test_lightly_tuned_minilm_starts_at_the_frozen_embedding_and_learns_only_its_top_layers():
    captions = ["Open a drawer", "Press a button from the top", "Open a drawer"]
    tuned = Critic(small_config(text_tune_layers=1))
    frozen = minilm()(captions)  # (3, 384)
    torch.testing.assert_close(tuned.text_top(captions), frozen, atol=1e-5, rtol=0)
    assert {k.split(".")[0] for k in tuned.state_dict()} >= {"text_top"}
    assert sum(p.numel() for p in tuned.text_top.parameters()) == 1_774_464  # one MiniLM layer
    tuned.text_top(captions).sum().backward()
    assert all(p.grad is not None for p in tuned.text_top.parameters())
    assert all(p.grad is None for p in minilm().model.parameters())  # the package's weights stay frozen


def test_tuned_layers_round_trip_through_a_checkpoint(tmp_path):
    from vlc_service import checkpoint

    model = Critic(small_config(text_tune_layers=1))
    with torch.no_grad():
        weight = model.text_top.layers[0].output.dense.weight
        weight.add_(0.05 * torch.randn_like(weight))  # as if trained
    checkpoint.save(tmp_path / "ck", model, extra={"render": {"width": 32, "height": 32}})
    loaded, _ = checkpoint.load(tmp_path / "ck")
    captions = ["Reach a goal position"]
    torch.testing.assert_close(loaded.encode_text(captions), model.encode_text(captions))
    assert not torch.allclose(loaded.text_top(captions), minilm()(captions))


def test_text_tune_layers_is_checked():
    import pytest

    with pytest.raises(ValueError, match="0-6"):
        small_config(text_tune_layers=7)
    with pytest.raises(ValueError, match="minilm"):
        ModelConfig.tiny().__class__(**{**ModelConfig.tiny().to_dict(), "text_tune_layers": 1})
