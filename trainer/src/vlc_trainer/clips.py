"""From episodes to training clips and batches.

- Frames: training draws one frame at random in each of 12 uniform intervals of the episode;
  evaluation takes `linspace` (paper App. A, C.1).
- Batches: C captions with one successful clip each (never two positives with the same
  caption: they would contradict each other's targets) plus F failure clips, any task.
- Augmentation: torchvision v2 on the whole (T, 3, H, W) clip at once, so every frame of a
  clip gets the same crop and colour change. On cached tower features (`features`), a clip
  comes from one cached augmented view of its episode, plus optional feature noise.
- Rewinding (ReWiND, Zhang et al. 2025): a success played forward to a random point and then
  backwards is an extra negative whose score must fall over the rewound part, so "later" alone
  no longer earns a higher score.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import torch
from torchvision.transforms import v2  # at import, not lazily: it loads Triton, which segfaults after an EGL frame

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
    step s (step 0, before any action, takes the first step's)."""
    with np.load(data.root / record.file, allow_pickle=False) as episode:
        rewards, steps = episode["rewards"], episode["frame_steps"]  # (S,), (F,): only these two are read
    return rewards[np.maximum(steps - 1, 0)].astype(np.float32)  # (F,)


def rewound_indices(n: int, rng: np.random.Generator, frames: int) -> tuple[np.ndarray, int]:
    """Forward from frame 0 to a random frame p, then back towards 0: (indices (frames,), turn).

    indices[turn:] run backwards (strictly below indices[turn - 1]); at least 2 frames each way.
    """
    if n < 3:
        raise ValueError(f"rewinding needs an episode of >= 3 frames, got {n}")
    peak = int(rng.integers(max(2, n // 3), n))  # the frame where time turns
    back_to = int(round(peak * (1 - rng.uniform(0.25, 0.9))))  # how far it rewinds
    back_to = min(back_to, peak - 1)
    path = peak + (peak - back_to)  # frames travelled, forward then back
    turn = int(np.clip(round(frames * peak / path), 2, frames - 2))  # frames spent going forward
    forward = np.linspace(0, peak, turn).round().astype(int)  # (turn,), rising to the peak
    backward = np.linspace(peak, back_to, frames - turn + 1)[1:]  # (frames - turn,), falling
    backward = np.minimum(np.floor(backward).astype(int), peak - 1)  # strictly below the peak
    backward = np.minimum.accumulate(backward)  # never rises again
    return np.concatenate([forward, backward]), turn


class FeatureNoise:
    """Feature-level augmentation for cached features: x + sigma * std(x) * N(0, 1), per clip."""

    def __init__(self, sigma: float, rng: np.random.Generator) -> None:
        self.sigma, self.rng = sigma, rng

    def __call__(self, clip: np.ndarray) -> np.ndarray:
        x = clip.astype(np.float32)  # (T, ...)
        return x + self.sigma * x.std() * self.rng.standard_normal(x.shape, dtype=np.float32)  # (T, ...)


@dataclasses.dataclass
class Batch:
    videos: np.ndarray  # (C + F + R, T, ...): C matched successes, F failures, R rewound successes
    captions: list[str]  # (C,): caption i belongs to video i
    ids: list[str]  # (C + F + R,)
    rewind_captions: list[int] = dataclasses.field(default_factory=list)  # (R,): caption of rewound clip r
    rewind_turns: list[int] = dataclasses.field(default_factory=list)  # (R,): its first backward frame
    own_captions: list[int] = dataclasses.field(default_factory=list)  # (C + F + R,): caption row, -1 = none
    rewards: np.ndarray | None = None  # (C + F + R, T): dense reward at each clip frame (with `rewards`)


class BatchSampler:
    """Draws batches of one success per distinct caption plus failures (and rewound successes).

    `store` is a FrameStore (uint8 frames) or a `features.FeatureStore` (cached features);
    `augment` maps a clip to an augmented clip; with several cached views, each clip comes
    from one of them at random. `variants(record)` lists the wordings of a success's caption
    (canonical first); each batch then uses one of them at random for each of its captions.

    Failures are drawn at random from all tasks (the paper's batch); with `same_task_failures`
    = k, k of them are failures of the batch's own captions instead, one per caption in turn:
    hard negatives, which only a critic that tells a success from a failure of the same task
    (not one task from another) can rank below their caption's success.

    `rewards(record)`, when given, is the dense reward at each of the episode's frames (F,);
    each batch then carries it at its clips' frames, for the dense-rank term.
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
        rewinds_per_batch: int = 0,
        variants: Callable[[EpisodeRecord], tuple[str, ...]] | None = None,
        same_task_failures: int = 0,
        rewards: Callable[[EpisodeRecord], np.ndarray] | None = None,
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
        self.store, self.rng, self.augment, self.variants = store, rng, augment, variants
        self.rewards = rewards
        self.frames = frames  # clip length: the model's max_frames
        self.views = getattr(store, "views", 1)
        self.captions_per_batch = min(captions_per_batch, len(self.captions))
        self.failures_per_batch = min(failures_per_batch, len(negatives))
        self.rewinds_per_batch = min(rewinds_per_batch, self.captions_per_batch)
        self.same_task_failures = min(same_task_failures, self.failures_per_batch)
        self.failures_of: dict[str, list[int]] = {}  # caption -> indices into negatives
        for i, record in enumerate(negatives):
            self.failures_of.setdefault(record.caption, []).append(i)

    def _clip(self, record: EpisodeRecord, indices: np.ndarray) -> np.ndarray:
        if self.views > 1:
            clip = self.store.clip(record, indices, int(self.rng.integers(self.views)))  # (T, ...)
        else:
            clip = self.store.clip(record, indices)  # (T, H, W, 3) or (T, ...)
        return self.augment(clip) if self.augment is not None else clip

    def sample(self) -> Batch:
        captions = list(self.rng.choice(self.captions, self.captions_per_batch, replace=False))
        chosen = [self.by_caption[c][self.rng.integers(len(self.by_caption[c]))] for c in captions]
        chosen += [self.negatives[i] for i in self._failures(captions)]
        frames, clips = [], []
        for record in chosen:  # indices, view and augmentation drawn per clip in turn
            frames.append(random_indices(record.n_frames, self.rng, self.frames))
            clips.append(self._clip(record, frames[-1]))
        rewind_captions, turns = [], []
        rewound = (
            self.rng.choice(len(captions), self.rewinds_per_batch, replace=False) if self.rewinds_per_batch else []
        )
        for i in rewound:
            record = chosen[i]
            if record.n_frames < 3:
                continue
            indices, turn = rewound_indices(record.n_frames, self.rng, self.frames)
            clips.append(self._clip(record, indices))
            frames.append(indices)
            chosen.append(record)
            rewind_captions.append(int(i))
            turns.append(turn)
        videos = np.stack(clips)  # (C + F + R, T, ...)
        row = {c: i for i, c in enumerate(captions)}
        own = [row.get(r.caption, -1) for r in chosen]  # (C + F + R,): before any rewording
        rewards = None
        if self.rewards is not None:
            taken = [self.rewards(r)[i] for r, i in zip(chosen, frames, strict=True)]  # (T,) each
            rewards = np.stack(taken).astype(np.float32)  # (C + F + R, T)
        if self.variants is not None:  # another wording of each caption, one per batch
            captions = [self._wording(r) for r in chosen[: len(captions)]]
        return Batch(videos, captions, [r.id for r in chosen], rewind_captions, turns, own, rewards)

    def _failures(self, captions: list[str]) -> list[int]:
        """Indices of this batch's failures: same-task ones first, the rest at random."""
        picks: list[int] = []
        for j in range(self.same_task_failures):
            taken = set(picks)
            own = [i for i in self.failures_of.get(captions[j % len(captions)], []) if i not in taken]
            if own:
                picks.append(int(own[self.rng.integers(len(own))]))
        rest = self.failures_per_batch - len(picks)  # tasks without failures leave their share random
        if rest:
            others = np.setdiff1d(np.arange(len(self.negatives)), picks)
            picks += [int(i) for i in self.rng.choice(others, rest, replace=False)]
        return picks

    def _wording(self, record: EpisodeRecord) -> str:
        words = self.variants(record)
        return words[int(self.rng.integers(len(words)))]
