"""Relabels: the closed loop's new scores for episodes an actor has already stored.

When vlc-loop publishes a gated checkpoint, the servers swap it in for new episodes, but the
actor's replay buffer still holds the old critic's rewards for every episode it has seen,
and SAC would go on fitting its Q-values to them (the very rewards the loop was retrained to
withdraw). So vlc-loop also rescores the actor's finished episodes still in its ring (from the
frozen features the server sent: no frame is sent again) and sends each actor one `Relabel`
message on vlc/<ns>/loop/relabel/<actor>: per episode, the new critic's score at every step.
The actor rewrites the critic part of those episodes' stored rewards (`actor.relabelling`).

`RelabelInbox` is the actor's end: a `BoundedInbox` (when full a relabel is dropped and
counted, and the next one, which covers the same ring, makes up for it); the training loop
decodes them between episodes.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import zenoh

from vlc_client import keys
from vlc_client.inbox import BoundedInbox
from vlc_client.proto import MAX_EPISODE_STEPS, Relabel

MAX_RELABEL_BYTES = 32 * 1024 * 1024
MAX_EPISODES = 4096


class RelabelDecodeError(ValueError):
    """A Relabel message that is not one, or is larger than the bounds allow."""


@dataclasses.dataclass(frozen=True)
class RelabelledScores:
    episode_id: str
    scores: np.ndarray  # (T + 1,) float32: S at steps 0..T under the new critic
    served_by: str  # the model whose rewards the actor stored for it


@dataclasses.dataclass(frozen=True)
class RelabelBatch:
    model_version: str
    episodes: list[RelabelledScores]


def encode_relabel(model_version: str, episodes: list[RelabelledScores]) -> bytes:
    message = Relabel(model_version=model_version, stamp_ns=time.time_ns())
    for e in episodes:
        message.episodes.add(episode_id=e.episode_id, scores=np.asarray(e.scores, np.float32).tolist(),
                             served_by=e.served_by)  # fmt: skip
    return message.SerializeToString()


def decode_relabel(payload: bytes, max_bytes: int = MAX_RELABEL_BYTES) -> RelabelBatch:
    """The episodes' new scores; RelabelDecodeError for bytes that are not a bounded Relabel."""
    if len(payload) > max_bytes:
        raise RelabelDecodeError(f"a relabel of {len(payload)} bytes is over the limit of {max_bytes}")
    message = Relabel()
    try:
        message.ParseFromString(payload)
    except Exception as err:  # protobuf's DecodeError and friends
        raise RelabelDecodeError(f"not a Relabel message: {err}") from err
    if not message.model_version:
        raise RelabelDecodeError("a relabel without the model that gave its scores")
    if len(message.episodes) > MAX_EPISODES:
        raise RelabelDecodeError(f"{len(message.episodes)} episodes in one relabel (at most {MAX_EPISODES})")
    episodes = []
    for e in message.episodes:
        scores = np.asarray(e.scores, np.float32)  # (T + 1,)
        if not e.episode_id or not 1 <= len(scores) <= MAX_EPISODE_STEPS or not np.isfinite(scores).all():
            raise RelabelDecodeError(
                f"episode {e.episode_id!r}: {len(scores)} scores, not 1..{MAX_EPISODE_STEPS} finite ones"
            )
        episodes.append(RelabelledScores(e.episode_id, scores, e.served_by))
    return RelabelBatch(message.model_version, episodes)


class RelabelInbox:
    """Subscribes to this actor's relabels; `drain` decodes those that arrived (bad ones counted)."""

    def __init__(self, session: zenoh.Session, namespace: str, actor_id: str, max_queued: int = 4) -> None:
        self._inbox = BoundedInbox(session, keys.loop_relabel(namespace, actor_id), max_queued)
        self.refused = 0

    @property
    def dropped(self) -> int:
        return self._inbox.dropped

    def drain(self) -> list[RelabelBatch]:
        batches = []
        for payload in self._inbox.payloads():
            try:
                batches.append(decode_relabel(payload))
            except RelabelDecodeError as err:
                self.refused += 1
                print(f"vlc-actor: a relabel was refused: {err}", flush=True)
        return batches

    def close(self) -> None:
        self._inbox.close()
