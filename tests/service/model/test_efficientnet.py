"""The pretrained EfficientNet-Lite tower: the real shipped weights, our module reading them."""

import pathlib

import matplotlib
import numpy as np
import pytest
import torch
from PIL import Image

from vlc_service.model import Critic, ModelConfig
from vlc_service.model.efficientnet import EfficientNetLite, SameConv, pretrained, weights_sha256

MILITARY_UNIFORM = 652  # ImageNet class


@pytest.fixture(scope="module")
def lite0():
    return pretrained("efficientnet-lite0")


def grace_hopper(size: int) -> torch.Tensor:
    """matplotlib's sample photo (Grace Hopper in uniform), uint8 (1, size, size, 3)."""
    path = pathlib.Path(matplotlib.get_data_path()) / "sample_data" / "grace_hopper.jpg"
    image = Image.open(path).convert("RGB").resize((size, size))
    return torch.from_numpy(np.array(image)).unsqueeze(0)


def test_the_shipped_weights_load_and_are_not_a_random_init(lite0):
    torch.manual_seed(0)
    random = EfficientNetLite("efficientnet-lite0")
    loaded, fresh = lite0.state_dict(), random.state_dict()
    assert len(loaded) == 296  # every tensor of the wheel's state dict, strict
    differ = [k for k in loaded if loaded[k].is_floating_point() and not torch.equal(loaded[k], fresh[k])]
    assert len(differ) > 200
    assert len(weights_sha256("efficientnet-lite0")) == 64


@torch.no_grad()
def test_the_pretrained_classifier_recognises_a_photo(lite0):
    """Every layer, the padding and the input scaling must be right for ImageNet top-1 to hold."""
    logits = lite0(grace_hopper(224))[0]  # (1000,)
    assert logits.argmax().item() == MILITARY_UNIFORM
    assert logits.softmax(-1)[MILITARY_UNIFORM] > 0.3


@torch.no_grad()
def test_lite2_loads_with_its_scaled_widths_and_depths():
    lite2 = pretrained("efficientnet-lite2")
    assert len(lite2._blocks) == 21 and lite2._blocks[-1]._project_conv.out_channels == 352
    assert lite2(grace_hopper(224))[0].argmax().item() == MILITARY_UNIFORM


def test_same_padding_is_tensorflows():
    """Stride 2 on an even size pads one pixel at the bottom/right only: the output keeps ceil(n / 2)."""
    conv = SameConv(1, 1, 3, stride=2, bias=False)
    conv.weight.data.fill_(1.0)
    x = torch.ones(1, 1, 4, 4)
    y = conv(x)  # (1, 1, 2, 2)
    assert y.shape == (1, 1, 2, 2)
    assert y[0, 0].tolist() == [[9.0, 6.0], [6.0, 4.0]]  # top-left window full, bottom/right padded


def tower_config(**overrides):
    base = dict(image_encoder="efficientnet-lite0", text_encoder="hashed", text_dim=16, width=32,
                heads=2)  # fmt: skip
    return ModelConfig(**{**base, **overrides})


@pytest.mark.parametrize("tune_blocks", [0, 1])
def test_cached_frozen_features_give_the_frame_features(tune_blocks):
    torch.manual_seed(0)
    critic = Critic(tower_config(tower_tune_blocks=tune_blocks)).eval()
    videos, _ = critic.fake_batch(2)
    frames = videos.flatten(0, 1)  # (24, 32, 32, 3)
    with torch.no_grad():
        direct = critic.encode_frames(frames)
        cached = critic.frames_from_frozen(critic.encode_frozen(frames).half())  # float16, as cached on disk
        alone = critic.encode_frames(frames[:1])
    torch.testing.assert_close(cached, direct, atol=2e-2, rtol=2e-2)
    torch.testing.assert_close(alone, direct[:1], atol=1e-5, rtol=1e-5)  # a frame's feature ignores its batch


def test_only_the_tuned_top_and_the_projection_are_trained_and_saved():
    frozen = Critic(tower_config())
    tuned = Critic(tower_config(tower_tune_blocks=1))
    assert not any(k.startswith("tower.") and "proj" not in k for k in frozen.state_dict())
    assert any(k.startswith("tower.top_blocks.0.") for k in tuned.state_dict())
    # Folded into the convs: no BatchNorm left to make a frame's feature depend on its batch in training.
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in tuned.tower.modules())


@torch.no_grad()
def test_folding_the_batch_norms_keeps_the_function(lite0):
    from vlc_service.model.efficientnet import fold_batch_norms

    frames = grace_hopper(96).expand(3, -1, -1, -1)
    folded = fold_batch_norms(pretrained("efficientnet-lite0"))
    torch.testing.assert_close(folded.features(frames), lite0.features(frames), atol=1e-4, rtol=1e-4)


def test_a_bad_tower_config_names_the_choices():
    with pytest.raises(ValueError, match="efficientnet-lite0"):
        ModelConfig(image_encoder="efficientnet-b7")
    with pytest.raises(ValueError, match="pretrained towers"):
        ModelConfig(tower_tune_blocks=1)
