"""Where each critic-rewarded episode lies in the replay buffer, so a relabel can rewrite it.

The reward stored for step t >= 1 of an episode is w_vlc * scaled(score_t - score_0) +
w_sparse * success_t (`VLCRewardEnv.combine`). A relabel from the closed loop (vlc-loop,
`vlc_client.relabel`) brings a newer critic's scores for the whole episode; the critic part is
recomputed from them, scaled by the actor's return scaler as it stands now (its statistics are
not updated: they follow the rewards the actor is sent, in order), and the sparse part is kept.
Transitions that have left the buffer since (it is a ring) are skipped, and so is an episode
whose length does not match the scores (it never is, unless the message is not for this run).
"""

from __future__ import annotations

import collections
import dataclasses
from collections.abc import Callable

import numpy as np

from vlc_client.actor.sac import ReplayBuffer
from vlc_client.relabel import RelabelBatch


@dataclasses.dataclass
class StoredEpisode:
    slots: list[int] = dataclasses.field(default_factory=list)  # step t's transition is at slots[t - 1]
    written: list[int] = dataclasses.field(default_factory=list)  # buffer.added just after each was stored
    success: list[bool] = dataclasses.field(default_factory=list)


class EpisodeSlots:
    """episode id -> its transitions' slots, for the episodes whose transitions are still stored."""

    def __init__(self, buffer: ReplayBuffer, max_episodes: int = 100_000) -> None:
        self.buffer, self.max_episodes = buffer, max_episodes
        self.episodes: collections.OrderedDict[str, StoredEpisode] = collections.OrderedDict()
        self.counts: collections.Counter[str] = collections.Counter()

    def add(self, episode_id: str, slot: int, success: bool) -> None:
        """Step t's transition of `episode_id` was stored at `slot` (steps come in order, from 1)."""
        stored = self.episodes.get(episode_id)
        if stored is None:
            self._forget_overwritten()
            stored = self.episodes[episode_id] = StoredEpisode()
        stored.slots.append(slot)
        stored.written.append(self.buffer.added)
        stored.success.append(success)

    def _forget_overwritten(self) -> None:
        while self.episodes:
            oldest = next(iter(self.episodes.values()))
            if len(self.episodes) < self.max_episodes and not self._gone(oldest.written[-1]):
                return
            self.episodes.popitem(last=False)

    def _gone(self, written: int | np.ndarray):
        return self.buffer.added - written >= self.buffer.size  # overwritten by a later transition

    def apply(self, batch: RelabelBatch, rewards_for: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> int:
        """Rewrite the stored rewards of `batch`'s episodes; `rewards_for(scores (T + 1,), successes (T,))`
        gives steps 1..T's new rewards. Returns how many transitions were rewritten."""
        rewritten = 0
        for relabelled in batch.episodes:
            stored = self.episodes.get(relabelled.episode_id)
            if stored is None:
                self.counts["unknown_episodes"] += 1  # not this run's, or already overwritten
                continue
            if len(relabelled.scores) != len(stored.slots) + 1:
                self.counts["mismatched_episodes"] += 1
                continue
            slots = np.asarray(stored.slots)  # (T,)
            rewards = rewards_for(relabelled.scores, np.asarray(stored.success, np.float32))  # (T,)
            keep = ~self._gone(np.asarray(stored.written)) & self.buffer.ready[slots]  # (T,)
            self.buffer.relabel(slots[keep], rewards[keep])
            rewritten += int(keep.sum())
        self.counts["relabels"] += 1
        self.counts["relabelled_transitions"] += rewritten
        return rewritten
