"""The ring on disk (`vlc-loop --save-episodes`): the on-policy episodes as a dataset vlc-train reads.

    OUT/episodes/
      dataset.json               format vlc-episodes, the offline data's render spec, "frames": false
      manifest.jsonl             one EpisodeRecord per kept episode (policy "on-policy")
      episodes/<task>/on-policy-<n>.npz     frame_steps, success, scores, served_by (no frames)
      features/<key>/            the frozen tower features, as vlc-features caches them:
        cache.json, index.jsonl, <task>/on-policy-<n>.npy   float16 (1, F, ...)

So `vlc-train --data OFFLINE OUT/episodes --negatives all` trains on the
policy's episodes with the same tower (its cache key matches; nothing is recomputed). The
frames never crossed the bus, so the dataset says `"frames": false` and anything that would
need them (another tower, vlc-eval on pixels) stops with an error naming that.
Bounded as the ring is: the last `per_caption` episodes of each caption; an episode that
leaves the ring leaves the disk (manifest and index rewritten atomically, files removed).
"""

from __future__ import annotations

import collections
import dataclasses
import hashlib
import io
import json
import pathlib
from typing import Any

import numpy as np

from vlc_client.atomic_files import write_bytes
from vlc_client.render_spec import RenderSpec
from vlc_service.episodes import FinishedEpisode
from vlc_trainer.data.dataset import FORMAT, FORMAT_VERSION, INFO_FILE, MANIFEST_FILE, read_manifest
from vlc_trainer.features import CacheLayout
from vlc_trainer.loop.ring import POLICY, OnPolicyEpisode


def _write_atomic(path: pathlib.Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    write_bytes(path, data)


class EpisodeArchive:
    """Writes each kept on-policy episode as a record, a small episode file and its cached features."""

    def __init__(self, root: pathlib.Path, render: RenderSpec, spec: dict[str, Any], per_caption: int, *,
                 created_by: str = "vlc-loop", name: str = POLICY, resume: bool = False) -> None:  # fmt: skip
        """`name` starts each episode's file name; `resume` keeps the episodes already there (a
        resumed vlc-harden) instead of starting afresh (vlc-loop, whose ring starts empty)."""
        self.root, self.spec, self.per_caption, self.name = root, spec, per_caption, name
        self.cache = CacheLayout(root, spec)
        info = {"format": FORMAT, "version": FORMAT_VERSION, "created_by": created_by, "frames": False,
                "frame_stride": 1, "render": render.to_dict(), "feature_spec": spec}  # fmt: skip
        _write_atomic(root / INFO_FILE, (json.dumps(info, indent=2, sort_keys=True) + "\n").encode())
        self.cache.write_spec()
        self.kept: dict[str, collections.deque] = {}  # caption -> records, oldest first
        for old in read_manifest(root):
            if resume:
                self.kept.setdefault(old.caption, collections.deque()).append(old)
            else:
                self._remove(old)
        self._rewrite()

    def drop(self, which) -> int:
        """Remove every kept episode whose record `which(record)` is true (a resumed round's own); how many."""
        gone = 0
        for ring in self.kept.values():
            for record in [r for r in ring if which(r)]:
                ring.remove(record)
                self._remove(record)
                gone += 1
        self._rewrite()
        return gone

    def load(self) -> list[OnPolicyEpisode]:
        """The kept episodes as the trainer holds them (features and scores read back), oldest first."""
        out = []
        for record in sorted((r for ring in self.kept.values() for r in ring), key=lambda r: r.index):
            with np.load(self.root / record.file, allow_pickle=False) as f:
                scores, served_by = f["scores"], str(f["served_by"])
            frozen = np.load(self.cache.path_of(record), allow_pickle=False)[0]  # (F, ...) float16
            first = -1 if record.first_success_step is None else record.first_success_step
            episode = FinishedEpisode(self.name, record.id, record.caption, served_by, frozen, scores, first, self.spec)
            out.append(OnPolicyEpisode(record, episode, record.index))
        return out

    def add(self, kept: OnPolicyEpisode) -> None:
        episode = kept.episode
        name = f"episodes/{kept.record.task}/{self.name}-{kept.arrival:06d}"
        buffer = io.BytesIO()
        success = np.zeros(episode.steps, bool)  # (T + 1,): from the first success on (the outcome's flag)
        if episode.success:
            success[episode.first_success_step :] = True
        np.savez_compressed(buffer, frame_steps=np.arange(episode.steps, dtype=np.int32), success=success,
                            scores=episode.scores, served_by=np.array(episode.model_version))  # fmt: skip
        data = buffer.getvalue()
        _write_atomic(self.root / f"{name}.npz", data)
        record = dataclasses.replace(kept.record, id=f"{kept.record.task}/{self.name}-{kept.arrival:06d}",
                                     file=f"{name}.npz", sha256=hashlib.sha256(data).hexdigest())  # fmt: skip
        self.cache.write_features(record, episode.frozen[None])  # (1, F, ...) float16: view 0, as served
        ring = self.kept.setdefault(record.caption, collections.deque())
        ring.append(record)
        while len(ring) > self.per_caption:
            self._remove(ring.popleft())
        self._rewrite()

    def _remove(self, record) -> None:
        (self.root / record.file).unlink(missing_ok=True)
        self.cache.path_of(record).unlink(missing_ok=True)

    def _rewrite(self) -> None:
        records = [r for ring in self.kept.values() for r in ring]
        manifest = "".join(r.to_json() + "\n" for r in records)
        index = "".join(CacheLayout.index_line(r) for r in records)
        _write_atomic(self.root / MANIFEST_FILE, manifest.encode())
        _write_atomic(self.cache.root / "index.jsonl", index.encode())

    @property
    def episodes(self) -> int:
        return sum(map(len, self.kept.values()))
