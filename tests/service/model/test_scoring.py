"""The shared scoring helpers on tiny random models, each against the plainest way to compute
the same thing: one `Critic.score` call per step, or per caption and clip."""

import dataclasses

import pytest
import torch

from vlc_service.model import Critic, ModelConfig, window
from vlc_service.model.scoring import CaptionTokens, clip_features, final_scores, step_scores, window_of


@pytest.fixture(scope="module", params=[12, 16], ids=["12-frame", "16-frame"])
def critic(request):
    torch.manual_seed(0)
    return Critic(dataclasses.replace(ModelConfig.tiny(), max_frames=request.param)).eval()


def frame_features(critic, n, seed=0):
    videos, _ = critic.fake_batch(1, frames=n, seed=seed)  # (1, n, H, W, 3)
    return critic.encode_frames(videos[0])  # (n, W)


@torch.no_grad()
@pytest.mark.parametrize("chunk", [64, 7, 1])
def test_step_scores_are_each_steps_window_scored_alone(critic, chunk):
    feats = frame_features(critic, 30)  # (30, W)
    text = critic.encode_text(["open the drawer"])  # (1, W)
    F = critic.config.max_frames
    reference = torch.stack([critic.score(text, feats[window(t, F)][None])[0, -1] for t in range(30)])  # (30,)
    torch.testing.assert_close(step_scores(critic, text, feats, chunk), reference, atol=1e-5, rtol=1e-5)


@torch.no_grad()
@pytest.mark.parametrize("chunk", [32, 2])
def test_final_scores_are_each_caption_against_each_clip_after_its_last_frame(critic, chunk):
    F = critic.config.max_frames
    clips = [frame_features(critic, F, seed=i) for i in range(5)]  # 5 x (F, W)
    text = critic.encode_text(["open the drawer", "push the button", "reach the goal"])  # (3, W)
    seen = []

    def features(some):
        seen.append(len(some))
        return torch.stack(list(some))  # (n, F, W)

    scores = final_scores(critic, text, clips, features, chunk)  # (5, 3)
    reference = torch.tensor([[critic.score(text[k : k + 1], v[None])[0, -1].item() for k in range(3)] for v in clips])
    torch.testing.assert_close(scores, reference, atol=1e-5, rtol=1e-5)
    assert sum(seen) == 5 and max(seen) <= chunk  # every clip once, at most `chunk` at a time


@torch.no_grad()
def test_clip_features_of_frames_are_each_frames_feature(critic):
    videos, _ = critic.fake_batch(2, frames=5)  # (2, 5, H, W, 3)
    feats = clip_features(critic, videos)  # (2, 5, W)
    torch.testing.assert_close(feats, torch.stack([critic.encode_frames(v) for v in videos]), atol=1e-5, rtol=1e-5)


@torch.no_grad()
def test_clip_features_of_cached_frozen_features_go_through_the_tower():
    torch.manual_seed(0)
    config = ModelConfig(image_encoder="efficientnet-lite0", text_encoder="hashed", text_dim=16,
                         width=32, heads=2)  # fmt: skip
    critic = Critic(config).eval()
    videos, _ = critic.fake_batch(2, frames=3)  # (2, 3, 32, 32, 3)
    frozen = critic.encode_frozen(videos.flatten(0, 1)).half().view(2, 3, -1)  # (2, 3, 1280), as cached on disk
    expected = critic.frames_from_frozen(frozen.flatten(0, 1)).view(2, 3, -1)  # (2, 3, W)
    torch.testing.assert_close(clip_features(critic, frozen), expected)


class CountingCritic(Critic):
    def __init__(self, config):
        super().__init__(config)
        self.encoded: list[list[str]] = []

    def encode_text(self, captions):
        self.encoded.append(list(captions))
        return super().encode_text(captions)


@torch.no_grad()
def test_caption_tokens_encode_each_caption_once_and_drop_the_least_recently_used():
    torch.manual_seed(0)
    critic = CountingCritic(ModelConfig.tiny()).eval()
    tokens = CaptionTokens(critic, capacity=2)
    first = tokens(["b", "a", "b"])  # (3, W)
    torch.testing.assert_close(first, critic.encode_text(["b", "a", "b"]))
    critic.encoded.clear()
    tokens(["a"])
    assert critic.encoded == []  # kept
    tokens(["c"])  # over capacity: "b", used least recently, goes
    tokens(["a", "b"])
    assert critic.encoded == [["c"], ["b"]]


def test_window_of_is_the_window():
    assert all(window_of(t, f) == window(t, f) for f in (12, 16) for t in range(40))
