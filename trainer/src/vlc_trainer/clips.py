"""From episodes to training clips and batches.

- Frames: training draws one frame at random in each of 12 uniform intervals of the episode;
  evaluation takes `linspace` (paper App. A, C.1).
- Batches: C captions with one successful clip each (never two positives with the same
  caption: they would contradict each other's targets) plus F failure clips, any task.
- Augmentation: torchvision v2 on the whole (T, 3, H, W) clip at once, so every frame of a
  clip gets the same crop and colour change.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
from torchvision.transforms import v2  # at import, not lazily: it loads Triton, which segfaults after an EGL frame

from vlc_trainer.data import Dataset, EpisodeRecord

FRAMES = 12


def random_indices(n: int, rng: np.random.Generator, frames: int = FRAMES) -> np.ndarray:
    """One index drawn uniformly in each of `frames` equal intervals of range(n)."""
    edges = np.linspace(0, n, frames + 1)  # (frames + 1,)
    low = np.floor(edges[:-1]).astype(int)  # (frames,)
    high = np.maximum(low + 1, np.floor(edges[1:]).astype(int))  # (frames,), never empty
    return np.minimum(rng.integers(low, high), n - 1)  # (frames,)


def even_indices(n: int, frames: int = FRAMES) -> np.ndarray:
    """`frames` indices spread evenly from the first to the last frame."""
    return np.linspace(0, n - 1, frames).round().astype(int)  # (frames,)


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


@dataclasses.dataclass
class Batch:
    videos: np.ndarray  # (C + F, T, H, W, 3) uint8: C matched successes, then F failures
    captions: list[str]  # (C,): caption i belongs to video i
    ids: list[str]  # (C + F,)


class BatchSampler:
    """Draws batches of one success per distinct caption plus failures."""

    def __init__(
        self,
        positives: list[EpisodeRecord],
        negatives: list[EpisodeRecord],
        store: FrameStore,
        captions_per_batch: int,
        failures_per_batch: int,
        rng: np.random.Generator,
        transform: v2.Transform | None = None,
    ) -> None:
        self.by_caption: dict[str, list[EpisodeRecord]] = {}
        for record in positives:
            self.by_caption.setdefault(record.caption, []).append(record)
        if not self.by_caption:
            raise ValueError("no successful episodes to train on")
        self.captions = sorted(self.by_caption)
        self.negatives = negatives
        self.store, self.rng, self.transform = store, rng, transform
        self.captions_per_batch = min(captions_per_batch, len(self.captions))
        self.failures_per_batch = min(failures_per_batch, len(negatives))

    def _clip(self, record: EpisodeRecord) -> np.ndarray:
        clip = self.store.clip(record, random_indices(record.n_frames, self.rng))  # (T, H, W, 3)
        return augment(clip, self.transform) if self.transform is not None else clip

    def sample(self) -> Batch:
        captions = list(self.rng.choice(self.captions, self.captions_per_batch, replace=False))
        chosen = [self.by_caption[c][self.rng.integers(len(self.by_caption[c]))] for c in captions]
        picks = (
            self.rng.choice(len(self.negatives), self.failures_per_batch, replace=False)
            if self.failures_per_batch
            else []
        )
        chosen += [self.negatives[i] for i in picks]
        videos = np.stack([self._clip(r) for r in chosen])  # (C + F, T, H, W, 3)
        return Batch(videos, captions, [r.id for r in chosen])
