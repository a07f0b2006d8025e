"""vlc-eval: how good is a critic as a reward? One command, one table (JSON + markdown).

On a held-out dataset made with shared scenes (`vlc-datagen --scenes S --successes S
--failures 5S --seed <unseen>`), per task:

- selection (paper Table 3): in each scene, one expert success against up to five failures
  from the same initial state; correct when the success scores highest. Also with the
  failures cut to the success's length, and under darker, noisy frames (App. F).
- hard selection: a noisy-policy success against noisy failures of the same scene, cut to
  its length, so neither the expert's style nor the episode's length gives it away.
- video->text R@1 over the evaluated tasks' captions; strict AUC success vs failure;
  confusable caption pairs.
- VOC (value-order correlation, as GVL and ReWiND report it): Spearman(step, score) along
  successes (should be high) and along failures (should be near 0).
- reward alignment: Spearman, along each noisy-policy episode, between the critic's per-step
  score and Meta-World's own dense reward: the offline sign of whether SAC can learn from it.

Each headline figure is a mean over tasks with a 95% bootstrap interval (scenes, or episodes,
resampled within each task). With a pretrained tower, clean frames are scored from the
dataset's cached tower features (DATA/features/, built on first use).

Beside each selection figure, the "more pixel motion wins" baseline says what is learned.

    vlc-eval --checkpoint models/vlc-mw50 --data data/mw50-eval --out models/vlc-mw50
"""

from __future__ import annotations

import dataclasses
import pathlib

from vlc_client.entrypoint import deferred
from vlc_service.checkpoint_files import read_config
from vlc_trainer import entrypoint

# The critic (torch) loads in main once the arguments are parsed: --help is fast.


@dataclasses.dataclass(frozen=True)
class Args:
    checkpoint: pathlib.Path
    """Checkpoint directory (config.json + model.safetensors)."""
    data: pathlib.Path
    """Held-out dataset with shared scenes (see the module help)."""
    out: pathlib.Path | None = None
    """Write NAME.json and NAME.md here (default: print only)."""
    name: str = "eval"
    """File stem of the written table (e.g. eval-mw10 for a held-out evaluation)."""
    tasks: str = "mw50"
    """Tasks to evaluate: mw50, mw40, mw10 or a list (only those in the data count)."""
    device: str = "cpu"
    """Torch device."""
    seed: int = 0
    """Seed of the perturbation noise."""
    progress: bool = True
    """Show a progress bar."""


def main(args: Args):
    read_config(args.checkpoint)  # a wrong --checkpoint is named before torch loads (seconds)
    return deferred("vlc_trainer.eval:main")(args)


def cli() -> None:
    entrypoint.run("vlc-eval", Args, main, __doc__)
