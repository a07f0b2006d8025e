"""Scoring many steps or many clips at once: the one home of what serving, training and
evaluation all do with a critic.

- `step_scores`: S at every step of one video, step t over its serving window of the
  frames up to t, which is what streaming gives step by step. The server's
  `LoadedModel.score_video` and vlc-eval's per-step figures both read it, so the evaluator
  measures the reward the server serves.
- `final_scores`: every caption against every clip, read after the clip's last frame
  (vlc-train's validation and vlc-eval's selection and video->text figures).
- `clip_features`: clips of frames, or of cached frozen tower features, to frame features
  (training, validation).
- `CaptionTokens`: each caption encoded once (the server, vlc-eval).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import TypeVar

import torch

from vlc_service.model.caption_cache import CaptionCache
from vlc_service.model.critic import Critic, window

Clip = TypeVar("Clip")


@functools.lru_cache(maxsize=4096)
def _window(t: int, frames: int) -> tuple[int, ...]:
    return tuple(window(t, frames))


def window_of(t: int, frames: int) -> list[int]:
    """window(t, frames), cached: the server asks for it at every step of every stream."""
    return list(_window(t, frames))


def step_scores(critic: Critic, text: torch.Tensor, feats: torch.Tensor, chunk: int = 64) -> torch.Tensor:
    """Per-step scores of one video: caption code (1, D), frame features (T, W) -> (T,).

    Step t is S over the frames at window(t) (the model's max_frames of them), read at the
    window's last position. `chunk` steps share an aggregator call, which bounds memory on a
    long video.
    """
    T, F = len(feats), critic.config.max_frames  # steps, window length
    scores = []
    for start in range(0, T, chunk):
        steps = range(start, min(T, start + chunk))
        windows = feats[torch.tensor([window_of(t, F) for t in steps])]  # (n, F, W)
        scores.append(critic.score(text.expand(len(steps), -1), windows)[:, -1])  # (n,): S at each step
    return torch.cat(scores)  # (T,)


def clip_features(critic: Critic, clips: torch.Tensor) -> torch.Tensor:
    """uint8 frames (V, T, H, W, 3) or cached frozen features (V, T, ...) -> (V, T, width)."""
    V, T = clips.shape[:2]  # clips, frames
    flat = clips.flatten(0, 1).to(critic.device)  # (V * T, ...)
    feats = critic.encode_frames(flat) if clips.dtype == torch.uint8 else critic.frames_from_frozen(flat)  # (V * T, W)
    return feats.view(V, T, -1)  # (V, T, W)


def final_scores(
    critic: Critic,
    text: torch.Tensor,
    clips: Sequence[Clip],
    features: Callable[[Sequence[Clip]], torch.Tensor],
    chunk: int = 32,
) -> torch.Tensor:
    """Every caption against every clip after its last frame: caption codes (K, D) -> (N, K).

    `features(some_clips)` gives the frame features (n, T, W) of a few clips, however the
    caller gets them (frames, cached tower features, perturbed pixels); `chunk` clips at a
    time bound memory.
    """
    out = []
    for start in range(0, len(clips), chunk):
        feats = features(clips[start : start + chunk])  # (n, T, W)
        out.append(critic.pairwise_scores(text, feats)[:, :, -1].T)  # (n, K): S after the last frame
    return torch.cat(out)  # (N, K)


class CaptionTokens:
    """Captions -> their tokens (B, width), each caption encoded once and kept.

    The least recently used are dropped beyond `capacity` (a server meets captions without
    end); a lock makes it safe to share between threads (the server's score queryable and
    its batch worker).
    """

    def __init__(self, critic: Critic, capacity: int = 1024) -> None:
        self.critic = critic
        self._cache = CaptionCache(capacity)

    @property
    def capacity(self) -> int:
        return self._cache.capacity

    def __call__(self, captions: list[str]) -> torch.Tensor:
        return self._cache.get(captions, self.critic.encode_text)  # (B, width)
