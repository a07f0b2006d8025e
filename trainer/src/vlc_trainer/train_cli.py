"""vlc-train: train the Video-Language Critic on vlc-datagen datasets.

Contrastive video-caption learning with failures as extra negatives, plus the ranking term
that makes a success's score rise (paper §3). With a pretrained tower (`--model.image-encoder
efficientnet-lite0`), its frozen features are computed once per dataset and cached beside it
(DATA/features/), so a training step runs only the temporal model. AdamW with linear warm-up and cosine decay;
the checkpoint kept in OUT/best is the one with the lowest validation video->text
cross-entropy (the paper's selection rule); OUT/last holds everything needed to resume.

    vlc-train --data data/mw50 --out runs/train-mw50
    vlc-train --data data/mw50 --out runs/train-mw50 --publish          # hot-swap into vlc-server
    torchrun --nproc-per-node 4 -m vlc_trainer.train --data ... --device cuda   # several GPUs
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Annotated, Literal

import tyro

from vlc_client.entrypoint import deferred
from vlc_client.tasks import resolve_tasks
from vlc_service.model.config import ModelConfig
from vlc_trainer import entrypoint
from vlc_trainer.publishing import Publishing

# The training code (torch) loads in cli() once the arguments are parsed: --help and a bad
# argument answer in well under a second.


@dataclasses.dataclass(frozen=True)
class Args:
    data: tuple[pathlib.Path, ...]
    """One or more vlc-datagen dataset directories."""
    out: pathlib.Path
    """Run directory: OUT/best (selected checkpoint), OUT/last (resumable), OUT/history.jsonl."""
    tasks: str = "mw50"
    """Tasks to train on: mw50, mw40 (holds out MW10), mw10 or a comma-separated list."""
    positives: Literal["all", "expert"] = "all"
    """Which successes are positives: every successful episode, or only the expert's."""
    negatives: Literal["all", "noisy", "none"] = "all"
    """Which failures are extra negatives: all, only noisy-policy ones, or none."""
    steps: int = 3000
    """Optimizer steps."""
    captions_per_batch: int = 16
    """Distinct captions per batch, one successful clip each."""
    failures_per_batch: int = 16
    """Failure clips per batch (negative columns)."""
    same_task_failures: int = 0
    """Of --failures-per-batch, this many are failures of the batch's own tasks (hard negatives: a success must outscore a failure of its own task, not only other tasks' videos); 0 = the paper's batch, failures of any task at random."""
    lr: float = 5e-4
    """Peak learning rate (AdamW)."""
    weight_decay: float = 0.01
    """AdamW weight decay."""
    text_lr_scale: float = 0.1
    """Learning rate of the tuned MiniLM layers (--model.text-tune-layers) as a share of --lr: lightly tuned."""
    tower_lr_scale: float = 0.1
    """Learning rate of the tuned tower blocks (--model.tower-tune-blocks) as a share of --lr: lightly tuned (at the full --lr they forget ImageNet within 200 steps: validation R@1 fell to 3%)."""
    warmup: int = 100
    """Linear warm-up steps, then cosine decay to zero."""
    alpha: float = 33.0
    """Weight of the ranking term (paper: 33)."""
    beta: float = 0.0
    """Weight of a term not in the paper: a failure's score rising under any caption (0: the paper's loss)."""
    augment: bool = True
    """Per-clip crop and colour augmentation of the frames (CNN and CLIP; a pretrained tower uses --views and --feature-noise)."""
    views: int = 1
    """Pretrained towers: cached views per frame; view 0 as rendered, the others one random crop and colour change per episode and view. Each clip comes from one view at random."""
    feature_noise: float = 0.0
    """Pretrained towers: Gaussian noise added to cached features, as a share of their std (0 = none)."""
    rewinds_per_batch: int = 0
    """Rewound successes per batch (played forward, then backwards: extra negatives whose score must fall while rewinding); 0 = the paper's batch."""
    gamma: float = 1.0
    """Weight of the rewind term (with --rewinds-per-batch)."""
    dense_rank: float = 0.0
    """Weight of a term not in the paper: under its own caption, a clip's scores should order its frames as Meta-World's dense reward of the training episode does (successes, failures of the batch's tasks, rewinds). Privileged supervision of the training tasks only; 0 = off."""
    dense_rank_delta: float = 0.05
    """With --dense-rank: frame pairs count when their dense reward differs by more than this share of the task's highest reward."""
    paraphrases: bool = False
    """Each batch words each caption as the task's canonical caption or one of its three paraphrases (vlc_trainer/text/paraphrases.tsv), at random; validation keeps the canonical ones."""
    val_fraction: float = 0.1
    """Share of episodes held out (by id) for checkpoint selection."""
    eval_every: int = 250
    """Validate, save OUT/last and maybe OUT/best every this many steps (and at the end)."""
    seed: int = 0
    """Seed of initialisation, batches and augmentation."""
    device: str = "cpu"
    """Torch device: cpu, cuda, cuda:1, ..."""
    threads: int = 0
    """Torch CPU threads (0 = torch's default)."""
    resume: bool = True
    """Continue from OUT/last when it exists."""
    stop_at: int = 0
    """Stop after this step (saving OUT/last) to resume later; 0 = run to --steps."""
    rerun: str | None = None
    """Loss curves to Rerun: save:PATH.rrd or connect:URL (default: off)."""
    progress: bool = True
    """Show a progress bar."""
    model: ModelConfig = ModelConfig()
    """The critic's architecture."""
    publishing: Annotated[Publishing, tyro.conf.OmitArgPrefixes] = Publishing()
    """Handing checkpoints to running servers over the bus."""

    def __post_init__(self) -> None:
        for name in ("steps", "captions_per_batch", "eval_every", "views"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        if not 0 < self.val_fraction < 1:
            raise ValueError(f"--val-fraction must be in (0, 1), got {self.val_fraction}")
        if self.publishing.publish_hold_s < 0 and self.publishing.publish_hold_s != -1:
            raise ValueError(f"--publish-hold-s must be >= 0 or -1, got {self.publishing.publish_hold_s}")
        if not 0 <= self.same_task_failures <= self.failures_per_batch:
            raise ValueError(f"--same-task-failures must be in 0..--failures-per-batch ({self.failures_per_batch}), "
                             f"got {self.same_task_failures}")  # fmt: skip
        for name in ("beta", "gamma", "feature_noise", "rewinds_per_batch", "dense_rank", "dense_rank_delta"):
            if getattr(self, name) < 0:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(self, name)}")
        if (self.views > 1 or self.feature_noise) and not self.model.pretrained_tower:
            raise ValueError("--views and --feature-noise apply to cached pretrained-tower features only")
        for name in ("text_lr_scale", "tower_lr_scale"):
            if getattr(self, name) <= 0:
                raise ValueError(f"--{name.replace('_', '-')} must be > 0, got {getattr(self, name)}")
        if self.rerun is not None and not self.rerun.startswith(("save:", "connect:")):
            raise ValueError(f"--rerun must be save:PATH or connect:URL, got {self.rerun!r}")
        resolve_tasks(self.tasks)


def cli() -> None:
    entrypoint.run("vlc-train", Args, deferred("vlc_trainer.train:main"), __doc__)
