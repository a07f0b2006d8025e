"""vlc-train: train the Video-Language Critic on vlc-datagen datasets.

Contrastive video-caption learning with failures as extra negatives, plus the ranking term
that makes a success's score rise (paper §3). The defaults are the shipped recipe: the frozen
ImageNet EfficientNet-Lite0 tower, whose features are computed once per dataset and cached
beside it (DATA/features/), so a training step runs only the temporal model. AdamW with linear warm-up and cosine decay;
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
from vlc_trainer.rerun_scalars import check_target

# The training code (torch) loads in cli() once the arguments are parsed: --help and a bad
# argument answer in well under a second.


# The shipped recipe is the defaults (models/vlc-mw50/README.md): the pretrained Lite0 tower,
# the noisy policy's failures as negatives, 1200 steps. The flags of the experiments that lost
# are retired; models/README.md keeps their rows and names the commit that last had them.
RECIPE_MODEL = ModelConfig(image_encoder="efficientnet-lite0")


Negatives = Literal["all", "noisy", "none"]  # which offline failures are extra negatives


@dataclasses.dataclass(frozen=True, kw_only=True)
class BatchRecipe:
    """What a training batch holds and how its loss weighs it: vlc-train's, and the closed loop's rounds' offline
    batch (vlc-loop, vlc-harden --round.*), one definition for both."""

    negatives: Negatives = "noisy"
    """Which failures are extra negatives: only the noisy policy's (the recipe: the expert-stopped ones cost 11 points of held-out selection, models/README.md), all, or none."""
    captions_per_batch: int = 16
    """Distinct captions per batch, one successful clip each."""
    failures_per_batch: int = 16
    """Failure clips per batch (negative columns), of any task at random."""
    weight_decay: float = 0.01
    """AdamW weight decay."""
    alpha: float = 33.0
    """Weight of the ranking term (paper: 33)."""
    val_fraction: float = 0.1
    """Share of episodes held out (by id) for checkpoint selection and the loop's gate (the same episodes for the same fraction)."""

    def __post_init__(self) -> None:
        if self.captions_per_batch < 1:
            raise ValueError(f"--captions-per-batch must be >= 1, got {self.captions_per_batch}")
        if not 0 < self.val_fraction < 1:
            raise ValueError(f"--val-fraction must be in (0, 1), got {self.val_fraction}")
        for name in ("failures_per_batch", "weight_decay", "alpha"):
            if getattr(self, name) < 0:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(self, name)}")

    def batch_recipe(self) -> dict[str, object]:
        """This recipe's fields by name (to build another command's options from them)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(BatchRecipe)}


@dataclasses.dataclass(frozen=True, kw_only=True)
class Args(BatchRecipe):
    data: tuple[pathlib.Path, ...]
    """One or more dataset directories: vlc-datagen's, or LeRobot datasets (imported once beside them, 96 px; vlc-features --lerobot-camera/--lerobot-size picks another import). The model takes their frame size."""
    out: pathlib.Path
    """Run directory: OUT/best (selected checkpoint), OUT/last (resumable), OUT/history.jsonl."""
    tasks: str = "mw50"
    """Tasks to train on: mw50, mw40 (holds out MW10), mw10, a comma-separated list, or all (every task of the data: a LeRobot dataset's task strings)."""
    steps: int = 1200
    """Optimizer steps."""
    lr: float = 5e-4
    """Peak learning rate (AdamW); what starts pretrained (tuned MiniLM layers or tower blocks) learns at a tenth of it."""
    warmup: int = 60
    """Linear warm-up steps, then cosine decay to zero."""
    augment: bool = True
    """Per-clip crop and colour augmentation of the frames (towers trained on pixels: the CNN and CLIP; cached tower features are not augmented)."""
    eval_every: int = 200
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
    model: ModelConfig = RECIPE_MODEL
    """The critic's architecture (its frame size comes from the data)."""
    publishing: Annotated[Publishing, tyro.conf.OmitArgPrefixes] = Publishing()
    """Handing checkpoints to running servers over the bus."""

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("steps", "eval_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        if self.publishing.publish_hold_s < 0 and self.publishing.publish_hold_s != -1:
            raise ValueError(f"--publish-hold-s must be >= 0 or -1, got {self.publishing.publish_hold_s}")
        check_target(self.rerun)
        if self.tasks != "all":
            resolve_tasks(self.tasks)


def cli() -> None:
    entrypoint.run("vlc-train", Args, deferred("vlc_trainer.train:main"), __doc__)
