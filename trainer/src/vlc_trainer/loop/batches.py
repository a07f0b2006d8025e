"""Training batches of the closed loop: the offline recipe's batch, and an on-policy batch.

Every step of a round trains on both (`rounds.py`): the offline batch is `vlc-train`'s own
(so the critic does not forget its tasks), the on-policy batch puts the policy's episodes
where the paper puts failures:

- its rows are the captions the actors are working on, each with one success: an on-policy
  success of that caption when there is one (with probability `p_on_policy`, else an offline
  success of it), or an offline success; then other offline captions up to C, for contrast;
- its extra columns are on-policy failures, so a failure is a negative for its own caption
  (the paper's failures-as-negatives rule, with the policy's failures: VICE's negatives);
- a caption with no success anywhere yet (a held-out task early in RL) has no row; its
  failures still enter as columns, and the failure-rise term under their own caption holds
  their scores flat (`own_caption_rise` in rounds.py).
"""

from __future__ import annotations

import numpy as np

from vlc_trainer.clips import Batch, random_indices
from vlc_trainer.data import EpisodeRecord
from vlc_trainer.loop.ring import OnPolicyEpisode, RingStore


class OnPolicyBatches:
    def __init__(
        self,
        episodes: list[OnPolicyEpisode],
        offline_positives: dict[str, list[EpisodeRecord]],
        offline_store,
        rng: np.random.Generator,
        *,
        captions_per_batch: int,
        failures_per_batch: int,
        frames: int,
        p_on_policy: float = 0.5,
    ) -> None:
        self.ring_store = RingStore(episodes)
        self.offline_store, self.rng, self.frames = offline_store, rng, frames
        self.offline_positives = offline_positives  # caption -> offline successes (training split)
        self.successes: dict[str, list[EpisodeRecord]] = {}
        self.failures: list[EpisodeRecord] = []
        for e in episodes:
            if e.record.success:
                self.successes.setdefault(e.record.caption, []).append(e.record)
            else:
                self.failures.append(e.record)
        self.on_captions = sorted({e.record.caption for e in episodes})
        self.captions_per_batch, self.failures_per_batch = captions_per_batch, failures_per_batch
        self.p_on_policy = p_on_policy

    @property
    def empty(self) -> bool:
        return not self.on_captions

    def _positive(self, caption: str) -> EpisodeRecord | None:
        own, offline = self.successes.get(caption, []), self.offline_positives.get(caption, [])
        if own and (not offline or self.rng.random() < self.p_on_policy):
            return own[self.rng.integers(len(own))]
        return offline[self.rng.integers(len(offline))] if offline else None

    def clip(self, record: EpisodeRecord, indices: np.ndarray) -> np.ndarray:
        if record in self.ring_store:
            return self.ring_store.clip(record, indices)  # (T, ...)
        return self.offline_store.clip(record, indices)  # (T, ...): view 0, no augmentation

    def sample(self) -> tuple[Batch, list[str]]:
        """Rows: on-policy captions with a success, then other offline captions; columns: their
        successes, then on-policy failures. `own_captions` names each clip's row (-1: none);
        the list gives each clip's own caption (a failure's may have no row)."""
        on = list(self.rng.permutation(self.on_captions))[: self.captions_per_batch]
        rows, positives = [], []
        for caption in on:
            positive = self._positive(caption)
            if positive is not None:
                rows.append(caption)
                positives.append(positive)
        others = [c for c in self.offline_positives if c not in set(on)]
        fill = min(len(others), self.captions_per_batch - len(rows))
        for caption in self.rng.choice(others, fill, replace=False) if fill else []:
            rows.append(str(caption))
            positives.append(self._positive(str(caption)))
        k = min(self.failures_per_batch, len(self.failures))
        failures = [self.failures[i] for i in self.rng.choice(len(self.failures), k, replace=False)] if k else []
        chosen = positives + failures
        clips = [self.clip(r, random_indices(r.n_frames, self.rng, self.frames)) for r in chosen]
        row = {c: i for i, c in enumerate(rows)}
        own = [row.get(r.caption, -1) for r in chosen]
        return Batch(np.stack(clips), rows, [r.id for r in chosen], own_captions=own), [r.caption for r in chosen]
