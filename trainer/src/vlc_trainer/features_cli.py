"""vlc-features: build the frozen tower's feature cache of datasets ahead of training.

vlc-train and vlc-eval build what is missing on first use; this builds it ahead, e.g. one
process per dataset side by side. What the cache holds and when it is rebuilt: features.py.

    vlc-features --data data/mw50-train --image-encoder efficientnet-lite0
    vlc-features --data data/mw50-train --image-encoder clip --clip-path ~/weights/clip-vit-b32
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
from typing import Any

from vlc_service.model.config import PRETRAINED_TOWERS, ModelConfig
from vlc_trainer import entrypoint

# torch and the tower load in main(), after the arguments are parsed: --help is fast.


@dataclasses.dataclass(frozen=True)
class Args:
    data: tuple[pathlib.Path, ...]
    """vlc-datagen dataset directories whose cache to build."""
    image_encoder: str = "efficientnet-lite0"
    """The pretrained tower (as --model.image-encoder of vlc-train): efficientnet-lite0, efficientnet-lite2 or clip."""
    clip_path: str = ""
    """With --image-encoder clip: the local CLIP directory (as --model.clip-path of vlc-train)."""
    lerobot_camera: str | None = None
    """A LeRobot dataset's camera to import (its feature key); default: its first, or the one import it has."""
    lerobot_size: int | None = None
    """A LeRobot dataset's import frame size (square; default 96, or its vlc-datagen export's own)."""
    tower_tune_blocks: int = 0
    """As --model.tower-tune-blocks of vlc-train: cache the input of the top this many blocks."""
    threads: int = 0
    """Torch CPU threads (0 = torch's default)."""
    progress: bool = True
    """Show a progress bar."""

    def __post_init__(self) -> None:
        if self.image_encoder not in PRETRAINED_TOWERS:
            raise ValueError(f"--image-encoder must be one of {PRETRAINED_TOWERS}, got {self.image_encoder!r}")
        self.model_config()  # a clip tower without --clip-path, or a bad cut, is refused before any work

    def model_config(self) -> ModelConfig:
        """The critic whose frozen tower runs (its text encoder never does)."""
        return ModelConfig(image_encoder=self.image_encoder, clip_path=self.clip_path,
                           tower_tune_blocks=self.tower_tune_blocks, text_encoder="hashed")  # fmt: skip


def main(args: Args) -> dict[str, Any]:
    import torch

    from vlc_service.model import Critic
    from vlc_trainer.features import FeatureCache, cache_spec
    from vlc_trainer.lerobot.importer import open_dataset

    if args.threads:
        torch.set_num_threads(args.threads)
    summary = {}
    for root in args.data:
        data = open_dataset(root, args.lerobot_camera, args.lerobot_size, args.progress)  # LeRobot: imported once
        critic = Critic(args.model_config()).eval()  # only its frozen tower runs
        cache = FeatureCache(data, cache_spec(critic, data.render))
        computed = cache.build(critic, list(data), args.progress)
        summary[str(root)] = {"cache": str(cache.root), "computed": computed, "episodes": len(data),
                              "dataset": str(data.root)}  # fmt: skip
    print(json.dumps(summary))
    return summary


def cli() -> None:
    entrypoint.run("vlc-features", Args, main, __doc__)


if __name__ == "__main__":
    cli()
