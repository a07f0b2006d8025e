"""From episodes to training clips and batches.

- Frames: training draws one frame at random in each of 12 uniform intervals of the episode;
  evaluation takes `linspace` (paper App. A, C.1).
- Batches: C captions with one successful clip each (never two positives with the same
  caption: they would contradict each other's targets) plus F failure clips, any task.
- Augmentation: torchvision v2 on the whole (T, 3, H, W) clip at once, so every frame of a
  clip gets the same crop and colour change. Cached tower features (`features`) are not
  augmented (cached augmented views and feature noise were experiments that lost:
  models/README.md).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import torch
from torchvision.transforms import v2

from vlc_trainer.data import Dataset, EpisodeRecord


def random_indices(n: int, rng: np.random.Generator, frames: int) -> np.ndarray:
    """One index drawn uniformly in each of `frames` equal intervals of range(n)."""
    edges = np.linspace(0, n, frames + 1)  # (frames + 1,)
    low = np.floor(edges[:-1]).astype(int)  # (frames,)
    high = np.maximum(low + 1, np.floor(edges[1:]).astype(int))  # (frames,), never empty
    return np.minimum(rng.integers(low, high), n - 1)  # (frames,)


def even_indices(n: int, frames: int) -> np.ndarray:
    """`frames` indices spread evenly from the first to the last frame."""
    return np.linspace(0, n - 1, frames).round().astype(int)  # (frames,)


def pixel_augmentation(size: int) -> Callable[[np.ndarray], np.ndarray]:
    """`augment` with `clip_augmentation(size)`, as BatchSampler takes it."""
    transform = clip_augmentation(size)
    return lambda clip: augment(clip, transform)


def clip_augmentation(size: int) -> v2.Transform:
    """Mild crop-and-resize plus colour jitter, the same for every frame of a clip."""
    return v2.Compose(
        [
            v2.RandomResizedCrop(size, scale=(0.8, 1.0), ratio=(0.9, 1.1), antialias=True),
            # No hue jitter: on the CPU it costs several times the rest of the augmentation.
            v2.ColorJitter(brightness=0.3, contrast=0.3, saturation=0.3),
        ]
    )


def augment(clip: np.ndarray, transform: v2.Transform) -> np.ndarray:
    """uint8 (T, H, W, 3) -> uint8 (T, H, W, 3), one set of random parameters for all T."""
    x = torch.from_numpy(clip).permute(0, 3, 1, 2)  # (T, 3, H, W)
    x = transform(x)  # (T, 3, H, W): leading dims share the parameters
    return x.permute(0, 2, 3, 1).contiguous().numpy()  # (T, H, W, 3)


class FrameStore:
    """The frames of chosen episodes, loaded once into memory (uint8)."""

    def __init__(self, pairs: list[tuple[Dataset, EpisodeRecord]]) -> None:
        loaded = {}
        for data, record in pairs:
            key = (str(data.root), record.id)
            if key not in loaded:
                episode = data.load(record)
                loaded[key] = (episode.frames, episode.frame_steps)  # (F, H, W, 3), (F,)
        # Records of different datasets may share ids: index by record identity.
        self._by_record = {id(r): loaded[(str(d.root), r.id)] for d, r in pairs}

    def clip(self, record: EpisodeRecord, indices: np.ndarray) -> np.ndarray:
        return self._by_record[id(record)][0][indices]  # (T, H, W, 3)

    def steps(self, record: EpisodeRecord) -> np.ndarray:
        return self._by_record[id(record)][1]  # (F,): the env step of each frame


def frame_rewards(data: Dataset, record: EpisodeRecord) -> np.ndarray:
    """Meta-World's dense reward at each stored frame (F,): rewards[s - 1] led to the state of
    step s (step 0, before any action, takes the first step's). vlc-eval's reward alignment."""
    with np.load(data.root / record.file, allow_pickle=False) as episode:
        rewards, steps = episode["rewards"], episode["frame_steps"]  # (S,), (F,): only these two are read
    return rewards[np.maximum(steps - 1, 0)].astype(np.float32)  # (F,)


@dataclasses.dataclass
class Batch:
    videos: np.ndarray  # (C + F, T, ...): C matched successes, then F failures
    captions: list[str]  # (C,): caption i belongs to video i
    ids: list[str]  # (C + F,)
    own_captions: list[int] = dataclasses.field(default_factory=list)  # (C + F,): caption row, -1 = none


class BatchSampler:
    """Draws batches of one success per distinct caption plus failures of any task at random
    (the paper's batch).

    `store` is a FrameStore (uint8 frames) or a `features.FeatureStore` (cached features);
    `augment` maps a clip to an augmented clip.
    """

    def __init__(
        self,
        positives: list[EpisodeRecord],
        negatives: list[EpisodeRecord],
        store,
        captions_per_batch: int,
        failures_per_batch: int,
        rng: np.random.Generator,
        augment: Callable[[np.ndarray], np.ndarray] | None = None,
        *,
        frames: int,
    ) -> None:
        self.by_caption: dict[str, list[EpisodeRecord]] = {}
        for record in positives:
            self.by_caption.setdefault(record.caption, []).append(record)
        if not self.by_caption:
            raise ValueError("no successful episodes to train on")
        self.captions = sorted(self.by_caption)
        self.negatives = negatives
        self.store, self.rng, self.augment = store, rng, augment
        self.frames = frames  # clip length: the model's max_frames
        self.captions_per_batch = min(captions_per_batch, len(self.captions))
        self.failures_per_batch = min(failures_per_batch, len(negatives))

    def sample(self) -> Batch:
        captions = list(self.rng.choice(self.captions, self.captions_per_batch, replace=False))
        chosen = [self.by_caption[c][self.rng.integers(len(self.by_caption[c]))] for c in captions]
        failures = self.rng.choice(len(self.negatives), self.failures_per_batch, replace=False)
        chosen += [self.negatives[int(i)] for i in failures]
        clips = []
        for record in chosen:  # indices and augmentation drawn per clip in turn
            clip = self.store.clip(record, random_indices(record.n_frames, self.rng, self.frames))  # (T, ...)
            clips.append(self.augment(clip) if self.augment is not None else clip)
        row = {c: i for i, c in enumerate(captions)}
        own = [row.get(r.caption, -1) for r in chosen]  # (C + F,)
        return Batch(np.stack(clips), captions, [r.id for r in chosen], own)  # videos (C + F, T, ...)
