"""Finished episodes as training data for the closed loop (`vlc-server --publish-episodes`).

While an episode streams, the scorer keeps, beside the projected features it scores with, the
frozen tower's feature of each frame (float16, on the CPU), its score and the actor's success
flag: an `EpisodeTrail`. When the episode's `last` step is scored the trail becomes a
`FinishedEpisode`, which the server publishes as an `EpisodeFeatures` message on
vlc/<ns>/loop/episode/<actor> for `vlc-loop` to train on: the tower ran once per frame, for
the reward, and never again. Episodes that end otherwise (evicted, refused) are never sent:
their outcome is unknown.

Cost: the frozen feature of a frame (1280 float16 for EfficientNet-Lite0: 2.5 KiB) per step
of every live episode, and one message of about steps x 2.5 KiB when it ends.
"""

from __future__ import annotations

import dataclasses
import json
import time
from typing import Any

import numpy as np

from vlc_client.proto import MAX_EPISODE_STEPS, EpisodeFeatures


@dataclasses.dataclass
class EpisodeTrail:
    """What a live episode has left behind so far: one entry per scored step."""

    frozen: list[np.ndarray] = dataclasses.field(default_factory=list)  # each (...) float16
    scores: list[float] = dataclasses.field(default_factory=list)
    first_success_step: int = -1

    def add(self, step: int, frozen: np.ndarray, score: float, success: bool | None) -> None:
        self.frozen.append(frozen)
        self.scores.append(score)
        if success and self.first_success_step < 0:
            self.first_success_step = step

    @property
    def nbytes(self) -> int:
        return sum(f.nbytes for f in self.frozen)


@dataclasses.dataclass(frozen=True)
class FinishedEpisode:
    actor_id: str
    episode_id: str
    caption: str
    model_version: str
    frozen: np.ndarray  # (T + 1, ...) float16: the frozen tower's feature of each frame
    scores: np.ndarray  # (T + 1,) float32: the server's score at each step
    first_success_step: int  # -1: no step succeeded
    feature_spec: dict[str, Any]

    @property
    def success(self) -> bool:
        return self.first_success_step >= 0

    @property
    def steps(self) -> int:
        return len(self.scores)


def finish(actor_id: str, episode_id: str, caption: str, version: str, trail: EpisodeTrail,
           spec: dict[str, Any]) -> FinishedEpisode:  # fmt: skip
    return FinishedEpisode(actor_id, episode_id, caption, version, np.stack(trail.frozen),
                           np.asarray(trail.scores, dtype=np.float32), trail.first_success_step, spec)  # fmt: skip


def encode_episode(episode: FinishedEpisode, server_id: str = "") -> bytes:
    frozen = np.ascontiguousarray(episode.frozen, dtype="<f2")  # (T + 1, ...)
    return EpisodeFeatures(
        actor_id=episode.actor_id, episode_id=episode.episode_id, caption=episode.caption,
        model_version=episode.model_version, success=episode.success,
        first_success_step=episode.first_success_step, steps=episode.steps,
        feature_shape=list(frozen.shape[1:]), features=frozen.tobytes(),
        feature_spec_json=json.dumps(episode.feature_spec, sort_keys=True), scores=episode.scores.tolist(),
        server_id=server_id, stamp_ns=time.time_ns(),
    ).SerializeToString()  # fmt: skip


class EpisodeDecodeError(ValueError):
    """The bytes are not a consistent EpisodeFeatures message."""


def decode_episode(payload: bytes, max_steps: int = MAX_EPISODE_STEPS) -> FinishedEpisode:
    """EpisodeFeatures bytes -> FinishedEpisode; EpisodeDecodeError names what is wrong."""
    msg = EpisodeFeatures()
    try:
        msg.ParseFromString(payload)
        spec = json.loads(msg.feature_spec_json)
    except Exception as err:
        raise EpisodeDecodeError(f"undecodable EpisodeFeatures: {err}") from err
    if not 0 < msg.steps <= max_steps:
        raise EpisodeDecodeError(f"an episode of {msg.steps} steps (1 to {max_steps} accepted)")
    shape = (msg.steps, *msg.feature_shape)
    if len(msg.features) != 2 * int(np.prod(shape)) or len(msg.scores) != msg.steps:
        raise EpisodeDecodeError(
            f"{len(msg.features)} feature bytes and {len(msg.scores)} scores for {msg.steps} steps of shape {shape[1:]}"
        )
    if not msg.caption or msg.first_success_step >= int(msg.steps) or msg.success != (msg.first_success_step >= 0):
        raise EpisodeDecodeError("an episode without a caption, or whose success and first success step disagree")
    frozen = np.frombuffer(msg.features, dtype="<f2").reshape(shape).astype(np.float16)
    return FinishedEpisode(msg.actor_id, msg.episode_id, msg.caption, msg.model_version, frozen,
                           np.asarray(msg.scores, dtype=np.float32), msg.first_success_step, spec)  # fmt: skip
