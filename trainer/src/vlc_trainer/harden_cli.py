"""vlc-harden: search against the critic, train on what it gets wrong, repeat.

Each round serves the current critic, searches plans against it on fresh mining scenes
(`vlc-bench optimize`'s search: CMA-ES against the critic, the critic + sparse success and
Meta-World's dense reward), and mines what the search found: the non-solutions that outscore
the scripted expert on their scene become negatives for their caption, the successes the
critic + sparse, dense and sparse searches found (and the expert's) positives. They join the mined set (OUT/mined,
the closed loop's on-disk episode format: records, scores and frozen tower features), and the
closed loop's trainer (`vlc-loop`'s round, `--round.*`: the offline batch beside a batch of
the mined episodes, the mined failures held flat under their caption) fine-tunes the critic,
gated on the offline validation split. A round that passes the gate is saved as OUT/published/round-N
and served by the next round. Every round is a line of OUT/rounds.jsonl; rerunning the same
command resumes after the last finished round.

    vlc-harden --checkpoint models/vlc-mw50 --data data/mw50-loop --out runs/harden-mw50
    vlc-harden --checkpoint models/vlc-mw40 --data data/mw50-loop --tasks mw40 \\
        --mine-tasks door-close-v3 drawer-open-v3 ... --out runs/harden-mw40   # mine only on MW40 tasks

The rounds' critics drift on the tasks no round mined (the mined batch moves every caption's
scores); `--retrain-steps N` then trains the starting checkpoint once on the whole mined set,
best with `--round.anchor` (the offline batch's scores held to the starting checkpoint's) and
`--round.gate-data` (a selection gate on held-out shared-scene data; docs/optimize.md):

    vlc-harden --checkpoint models/vlc-mw50 --data data/mw50-loop --out runs/harden-mw50 --rounds 4 \
        --retrain-steps 600 --round.anchor 1 --round.gate-data data/mw50-gate2

Mining scenes come from run seed --scene-seed (20 000), never the optimizer's evaluation scenes
(10 000); a mining task the checkpoint never trained on is refused (it would leak a held-out task).
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Annotated, Literal

import tyro

from vlc_client.entrypoint import deferred
from vlc_client.tasks import caption_of, resolve_tasks
from vlc_service import checkpoint_files
from vlc_trainer import entrypoint
from vlc_trainer.bench.optimize_options import DEFAULT_TASKS, EVAL_SCENE_SEED, MINING_SCENE_SEED
from vlc_trainer.loop_cli import RoundSettings
from vlc_trainer.rerun_scalars import check_target
from vlc_trainer.search.options import SearchOptions


@dataclasses.dataclass(frozen=True)
class Args:
    checkpoint: pathlib.Path
    """The critic to harden (round 0 serves it; each passing round's weights are served by the next)."""
    data: tuple[pathlib.Path, ...]
    """Offline datasets rendered as the checkpoint's frames (its training data, with cached tower features): mixed into every step, and their validation split gates each round."""
    out: pathlib.Path = pathlib.Path("runs/harden")
    """Run directory: OUT/rounds.jsonl, OUT/pairs.jsonl (every search), OUT/mined (the mined episodes), OUT/published/round-N."""
    rounds: int = 3
    """Rounds to run in all (a rerun resumes after the last finished one). 0, with --retrain-steps: no search, only the retraining on what OUT/mined holds (e.g. scripts/mine_policies.py's RL episodes)."""
    mine_tasks: tuple[str, ...] = DEFAULT_TASKS
    """Tasks searched for mining (for a held-out critic: its training tasks only)."""
    scenes_per_round: int = 1
    """New mining scenes per task each round (round r mines scene numbers (r-1)*N .. r*N-1)."""
    scene_seed: int = MINING_SCENE_SEED
    """Run seed of the mining scenes (never the optimizer's evaluation seed, 10 000)."""
    objectives: tuple[str, ...] = ("critic", "critic+sparse", "dense")
    """Searches run each round (critic and critic+sparse mine; dense says where the plan space can succeed)."""
    search: Annotated[SearchOptions, tyro.conf.OmitArgPrefixes] = SearchOptions()
    """How each search runs: its plans, CMA-ES and rollouts (the search options below, as vlc-bench optimize)."""
    keep_plans: int = 8
    """Mined per pair at most: non-solutions above the expert (highest first) and successes (lowest critic return first)."""
    tasks: str = "mw50"
    """Offline tasks mixed into training: mw50, mw40, mw10 or a comma list."""
    round: RoundSettings = RoundSettings(steps_per_round=150)
    """How each round trains on the offline batch and the mined batch, and its gate: the closed loop's round (docs/loop.md), with the mined non-solutions as its on-policy failures and the mined successes as its on-policy positives."""
    retrain_steps: int = 0
    """After the rounds: train the starting checkpoint once on everything OUT/mined holds (every round's finds) for this many steps with --round's recipe and gates, saved as OUT/retrained if it passes (OUT/retrained.json either way; rerun with the same settings: kept). Rerun with every round done and another --round recipe (e.g. --round.tune captions-deep) to retrain that way on the same finds. 0: no retraining."""
    keep_mined: int = 512
    """Mined episodes kept per caption (the oldest go first)."""
    negatives_above: Literal["expert", "success"] = "expert"
    """Which mined failures become negatives: those scored above the scripted expert (expert), or above the expert or the best success the searches found, whichever is lower (success: a failure ranked above a success reached another way, e.g. dense's optimum)."""
    tune_mined_successes: bool = False
    """With --round.tune captions or captions-deep: also tune the captions whose only finds are successes the searches reached (positives, no exploit), not only those with a mined non-solution. A success the critic scores below its own failures is something it gets wrong too; off: the recipe the shipped critic was made with."""
    seed: int = 0
    """Seed of the searches and the training batches."""
    threads: int = 1
    """Torch threads of the trainer (the server and the workers take the other cores)."""
    progress: bool = True
    rerun: str | None = None
    """Each round's figures to Rerun too (beside OUT/rounds.jsonl): save:PATH.rrd or connect:URL."""

    def __post_init__(self) -> None:
        if self.retrain_steps < 0:
            raise ValueError(f"--retrain-steps must be >= 0, got {self.retrain_steps}")
        if self.rounds < 0 or (self.rounds == 0 and self.retrain_steps == 0):
            raise ValueError(f"--rounds must be >= 1, or 0 with --retrain-steps; got {self.rounds}")
        for name in ("scenes_per_round", "keep_mined", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        if self.scene_seed == EVAL_SCENE_SEED:
            raise ValueError(f"--scene-seed {EVAL_SCENE_SEED} holds the optimizer's evaluation scenes: mine elsewhere")
        if "critic" not in self.objectives:
            raise ValueError("--objectives must include critic: its non-solutions are what a round mines")
        check_target(self.rerun)
        resolve_tasks(self.tasks)
        for task in self.mine_tasks:
            caption_of(task)
        try:
            trained = set(checkpoint_files.read_config(self.checkpoint).tasks)
        except checkpoint_files.CheckpointError as err:
            raise ValueError(f"cannot read the checkpoint {self.checkpoint}: {err}") from None
        unseen = [t for t in self.mine_tasks if trained and t not in trained]
        if unseen:
            raise ValueError(
                f"{self.checkpoint} never trained on {unseen}: mining there would train on a held-out task"
            )


def cli() -> None:
    # stop_on_sigterm: a vlc-harden stopped by `kill` still stops its server and rollout workers
    entrypoint.run("vlc-harden", Args, deferred("vlc_trainer.harden:main"), __doc__, stop_on_sigterm=True)


if __name__ == "__main__":
    cli()
