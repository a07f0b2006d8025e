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
    model = Critic(ModelConfig(image_size=32, cnn_channels=(8,), width=32, heads=2))
    assert not any(k.startswith(("hashed_text", "model.")) for k in model.state_dict())
    assert model.encode_text(["Reach a goal position"]).shape == (1, 32)
