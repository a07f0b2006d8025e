"""Cached frozen-tower features: a frame's pretrained features are computed once per dataset.

With a frozen image tower, a training step needs only the temporal model, so the tower runs
once over every stored frame and its output is kept beside the dataset:

    DATA/features/<key>/
      cache.json          what the features are: tower, its weights' sha256, the cut, frame size,
                          render spec (the key is a hash of exactly this)
      index.jsonl         one line per finished episode: id, the episode file's sha256, file
      <task>/<policy>-<index>.npy   float16 (1, F, ...): the episode's F frames (one view: the
                                    leading axis is kept so caches made before stay readable)

Anything that changes the features (another tower or weights, tuned blocks, resolution, render
spec) gives another key and so another directory: a stale cache is never read. An
episode whose file changed (its sha256) is recomputed. Building is resumable (finished episodes
are skipped) and bounded (one episode in memory at a time).

vlc-train and vlc-eval build what is missing on first use; `vlc-features` builds it ahead (one
process per dataset runs them side by side):

    vlc-features --data data/mw50-train --image-encoder efficientnet-lite0   # features_cli.py
"""

from __future__ import annotations

import hashlib
import json
import pathlib
import sys
from typing import Any

import numpy as np
import torch
import tqdm

from vlc_client.atomic_files import replacing, write_text
from vlc_client.render_spec import RenderSpec
from vlc_service.model import Critic
from vlc_service.model.feature_spec import feature_spec
from vlc_trainer.data import Dataset, EpisodeRecord

CACHE_DIR = "features"
BATCH = 64  # frames per tower call


def cache_spec(critic: Critic, render: RenderSpec) -> dict[str, Any]:
    """Everything the cached numbers depend on (one definition, shared with the server)."""
    return feature_spec(critic, render)


def cache_key(spec: dict[str, Any]) -> str:
    digest = hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:12]
    return f"{spec['tower']['name']}-{spec['image_size']}px-cut{spec['tune_blocks']}-v{spec['views']}-{digest}"


class CacheLayout:
    """Where one spec's cached features of a dataset live and how each file is written: the
    layout above, shared by vlc-features and the loop's episode archive (which writes features
    that arrived over the bus instead of computing them)."""

    def __init__(self, dataset_root: pathlib.Path, spec: dict[str, Any]) -> None:
        self.spec = spec
        self.root = dataset_root / CACHE_DIR / cache_key(spec)

    def path_of(self, record: EpisodeRecord | str) -> pathlib.Path:
        """The features file of an episode (its record, or its dataset file name `episodes/...npz`)."""
        file = record if isinstance(record, str) else record.file
        return self.root / pathlib.Path(file).relative_to("episodes").with_suffix(".npy")

    def write_spec(self) -> None:
        self.root.mkdir(parents=True, exist_ok=True)
        write_text(self.root / "cache.json", json.dumps(self.spec, indent=2, sort_keys=True) + "\n")

    def write_features(self, record: EpisodeRecord | str, feats: np.ndarray) -> None:
        """One episode's features, (1, F, ...) float16, whole or not at all."""
        path = self.path_of(record)
        path.parent.mkdir(parents=True, exist_ok=True)
        with replacing(path) as tmp, open(tmp, "wb") as file:
            np.save(file, feats, allow_pickle=False)

    @staticmethod
    def index_line(record: EpisodeRecord) -> str:
        """index.jsonl's line of a finished episode: a changed episode file (sha256) is recomputed."""
        return json.dumps({"id": record.id, "sha256": record.sha256, "file": record.file}) + "\n"


class FeatureCache(CacheLayout):
    """The cache directory of one dataset for one spec."""

    def __init__(self, data: Dataset, spec: dict[str, Any]) -> None:
        super().__init__(data.root, spec)
        self.data = data
        self.index = self._read_index()

    def _read_index(self) -> dict[str, str]:
        path = self.root / "index.jsonl"
        if not path.exists():
            return {}
        index = {}
        for line in path.read_text().splitlines():
            try:
                entry = json.loads(line)
                index[entry["id"]] = entry["sha256"]
            except (ValueError, KeyError):
                continue  # a torn last line: that episode is computed again
        return index

    def fresh(self, record: EpisodeRecord) -> bool:
        return self.index.get(record.id) == record.sha256 and self.path_of(record).is_file()

    def missing(self, records: list[EpisodeRecord]) -> list[EpisodeRecord]:
        return [r for r in records if not self.fresh(r)]

    def build(self, critic: Critic, records: list[EpisodeRecord], progress: bool = True) -> int:
        """Compute what is missing; returns how many episodes were computed."""
        todo = self.missing(records)
        if not todo:
            return 0
        self.write_spec()
        frames_total = sum(r.n_frames for r in todo)
        bar = tqdm.tqdm(total=frames_total, unit="frame", desc=f"features {self.data.root.name}",
                        disable=not progress, file=sys.stderr)  # fmt: skip
        with open(self.root / "index.jsonl", "a") as index:
            for record in todo:
                frames = self.data.load(record).frames  # (F, H, W, 3) uint8
                feats = encode(critic, frames)[None]  # (1, F, ...) float16: one view
                self.write_features(record, feats)
                index.write(self.index_line(record))
                index.flush()
                self.index[record.id] = record.sha256
                bar.update(feats.shape[0] * feats.shape[1])
        bar.close()
        return len(todo)

    def load(self, record: EpisodeRecord) -> np.ndarray:
        return np.load(self.path_of(record), allow_pickle=False)[0]  # (F, ...) float16


@torch.no_grad()
def encode(critic: Critic, frames: np.ndarray) -> np.ndarray:
    """uint8 (F, H, W, 3) -> the tower's frozen features (F, ...) as float16."""
    chunks = [critic.encode_frozen(torch.from_numpy(np.ascontiguousarray(frames[i : i + BATCH])))
              for i in range(0, len(frames), BATCH)]  # fmt: skip
    return torch.cat(chunks).cpu().to(torch.float16).numpy()  # (F, ...)


def build_caches(
    critic: Critic, pairs: list[tuple[Dataset, EpisodeRecord]], progress: bool = True
) -> dict[str, FeatureCache]:
    """One FeatureCache per dataset root, complete for the given records."""
    by_root: dict[str, tuple[Dataset, list[EpisodeRecord]]] = {}
    for data, record in pairs:
        by_root.setdefault(str(data.root), (data, []))[1].append(record)
    caches = {}
    for root, (data, records) in by_root.items():
        cache = FeatureCache(data, cache_spec(critic, data.render))
        cache.build(critic, records, progress)
        caches[root] = cache
    return caches


class FeatureStore:
    """Cached features of chosen episodes in memory; `clip` and `steps` as `clips.FrameStore`."""

    def __init__(self, pairs: list[tuple[Dataset, EpisodeRecord]], caches: dict[str, FeatureCache]) -> None:
        loaded = {}
        for data, record in pairs:
            key = (str(data.root), record.id)
            if key not in loaded:
                loaded[key] = caches[str(data.root)].load(record)  # (F, ...)
        self._by_record = {id(r): loaded[(str(d.root), r.id)] for d, r in pairs}
        self._steps = {id(r): _frame_steps(d, r) for d, r in pairs}

    def clip(self, record: EpisodeRecord, indices: np.ndarray) -> np.ndarray:
        return self._by_record[id(record)][indices]  # (T, ...) float16

    def steps(self, record: EpisodeRecord) -> np.ndarray:
        return self._steps[id(record)]  # (F,)


def _frame_steps(data: Dataset, record: EpisodeRecord) -> np.ndarray:
    """The env step of each stored frame (the episode's frame_steps), without loading frames."""
    with np.load(data.root / record.file, allow_pickle=False) as episode:
        return episode["frame_steps"]  # (F,)
