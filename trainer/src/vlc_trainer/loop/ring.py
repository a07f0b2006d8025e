"""The actors' finished episodes, as the trainer keeps them: a ring of the last N per caption.

`vlc-server --publish-episodes` sends every complete episode as an `EpisodeFeatures` message
(its frames' frozen tower features, caption, outcome, the model that scored it and its
scores). `EpisodeCollector` subscribes to them through a `BoundedInbox` (when full, episodes are
dropped and counted), and the trainer's thread decodes them into the ring in `drain`. Each kept episode becomes an `EpisodeRecord` (task from its
caption, policy "on-policy", success at any step) whose features `loop.batches.OnPolicyBatches`
reads through `RingStore`, so on-policy episodes train exactly as cached offline ones do.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import logging
from typing import Any

import numpy as np
import zenoh

from vlc_client import keys
from vlc_client.inbox import BoundedInbox
from vlc_client.proto import MAX_EPISODE_STEPS
from vlc_client.render_spec import RenderSpec
from vlc_client.tasks import MW50, caption_of
from vlc_service.episodes import EpisodeDecodeError, FinishedEpisode, decode_episode
from vlc_trainer.data import EpisodeRecord

log = logging.getLogger("vlc.loop")
POLICY = "on-policy"
TASK_OF_CAPTION = {caption_of(task): task for task in MW50}


@dataclasses.dataclass(frozen=True)
class OnPolicyEpisode:
    record: EpisodeRecord
    episode: FinishedEpisode
    arrival: int  # 0, 1, ...: the order the trainer received episodes in


def record_of(episode: FinishedEpisode, arrival: int) -> EpisodeRecord:
    """The training record of an on-policy episode: success at any step is its outcome."""
    task = TASK_OF_CAPTION.get(episode.caption, "other")
    first = episode.first_success_step
    render = RenderSpec.from_dict(episode.feature_spec["render"])  # how the server's frames were rendered
    return EpisodeRecord(
        id=f"{POLICY}/{episode.actor_id}/{episode.episode_id}/{arrival}", file="", task=task,
        caption=episode.caption, policy=POLICY, index=arrival, success=episode.success,
        length=episode.steps - 1, first_success_step=first if first >= 0 else None, n_frames=episode.steps,
        frame_stride=1, camera=render.camera, width=render.width, height=render.height,
        seed=0, scene_mt1_seed=-1, scene_index=-1, source=f"bus:{episode.actor_id}/{episode.episode_id}",
    )  # fmt: skip


class EpisodeRing:
    """The last `per_caption` episodes of each caption, with their features in memory."""

    def __init__(self, per_caption: int, spec: dict[str, Any]) -> None:
        self.per_caption = per_caption
        self.spec = json.loads(json.dumps(spec, sort_keys=True))  # what every episode's features must be
        self.by_caption: dict[str, collections.deque[OnPolicyEpisode]] = {}
        self.received = 0
        self.refused: collections.Counter[str] = collections.Counter()

    def add(self, episode: FinishedEpisode) -> OnPolicyEpisode | None:
        """Keep `episode` (dropping its caption's oldest past the bound); None when refused."""
        if episode.feature_spec != self.spec:
            self.refused["other features"] += 1
            log.warning("episode %s/%s refused: its features are not this model's (%s)",
                        episode.actor_id, episode.episode_id, episode.feature_spec.get("tower"))  # fmt: skip
            return None
        kept = OnPolicyEpisode(record_of(episode, self.received), episode, self.received)
        self.received += 1
        ring = self.by_caption.setdefault(episode.caption, collections.deque(maxlen=self.per_caption))
        ring.append(kept)
        return kept

    def episodes(self) -> list[OnPolicyEpisode]:
        return [e for ring in self.by_caption.values() for e in ring]

    def since(self, arrival: int) -> list[OnPolicyEpisode]:
        """The kept episodes received at or after `arrival`."""
        return [e for e in self.episodes() if e.arrival >= arrival]

    @property
    def nbytes(self) -> int:
        return sum(e.episode.frozen.nbytes + e.episode.scores.nbytes for e in self.episodes())


class RingStore:
    """`clip` and `steps` of on-policy records (as `features.FeatureStore`), from the ring."""

    def __init__(self, episodes: list[OnPolicyEpisode]) -> None:
        self._by_record = {id(e.record): e.episode.frozen for e in episodes}

    def __contains__(self, record: EpisodeRecord) -> bool:
        return id(record) in self._by_record

    def clip(self, record: EpisodeRecord, indices: np.ndarray) -> np.ndarray:
        return self._by_record[id(record)][indices]  # (T, ...) float16: the frames as served

    def steps(self, record: EpisodeRecord) -> np.ndarray:
        return np.arange(record.n_frames)  # (F,): a frame every step


class EpisodeCollector:
    """Subscribes to vlc/<ns>/loop/episode/*; `drain` decodes what arrived into the ring."""

    def __init__(self, session: zenoh.Session, namespace: str, ring: EpisodeRing, max_queued: int = 256,
                 max_steps: int = MAX_EPISODE_STEPS) -> None:  # fmt: skip
        self.ring, self.max_steps = ring, max_steps
        self._inbox = BoundedInbox(session, keys.loop_episodes(namespace), max_queued)
        self.bytes_received = 0

    @property
    def dropped(self) -> int:
        return self._inbox.dropped

    def drain(self) -> list[OnPolicyEpisode]:
        """Every episode queued so far, decoded and kept (the bad ones counted and logged)."""
        kept = []
        for payload in self._inbox.payloads():
            self.bytes_received += len(payload)
            try:
                episode = decode_episode(payload, self.max_steps)
            except EpisodeDecodeError as err:
                self.ring.refused["undecodable"] += 1
                log.warning("an episode message was refused: %s", err)
                continue
            added = self.ring.add(episode)
            if added is not None:
                kept.append(added)
        return kept

    def close(self) -> None:
        self._inbox.close()
