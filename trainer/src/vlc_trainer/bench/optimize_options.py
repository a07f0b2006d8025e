"""`vlc-bench optimize`'s options, torch-free (its code loads when it runs)."""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Annotated

import tyro

from vlc_client.actor.task_env import evaluation_seed
from vlc_client.tasks import caption_of
from vlc_service import checkpoint_files
from vlc_service.checkpoint_files import default_checkpoint
from vlc_trainer.search import OBJECTIVES
from vlc_trainer.search.options import SearchOptions

# Tasks with a large visible change that 5 held actions can do (a dense-reward search does
# them): where a camera critic's optimum can be judged at all.
DEFAULT_TASKS = (
    "door-close-v3", "drawer-open-v3", "drawer-close-v3", "plate-slide-v3", "window-open-v3",
    "window-close-v3", "button-press-topdown-v3", "handle-press-v3", "coffee-button-v3", "faucet-close-v3",
)  # fmt: skip
# The scenes the optimizer is judged on: vlc-actor's evaluation scenes (run seed 0 + 10 000),
# which no vlc-datagen default (seeds 0 and 1) ever made; hardening mines on MINING_SCENE_SEED.
EVAL_SCENE_SEED = evaluation_seed(0)
MINING_SCENE_SEED = 20_000


@dataclasses.dataclass(frozen=True)
class OptimizeBench:
    """Search plans in Meta-World against a served critic (and against Meta-World's dense reward, and at random): does the critic's optimum do the task?"""

    checkpoint: pathlib.Path = default_checkpoint()
    """The critic to search against, served by a vlc-server this bench starts (default: models/vlc-mw50)."""
    name: str | None = None
    """The critic's name in the summary (default: the checkpoint directory's name)."""
    tasks: tuple[str, ...] = DEFAULT_TASKS
    """Meta-World tasks to search on."""
    scenes: int = 5
    """Scenes per task: scene numbers 0..N-1 of --scene-seed."""
    pairs: tuple[str, ...] = ()
    """Search only these (task, scene) pairs, each TASK:N (scene N of --scene-seed), instead of every task of --tasks on scenes 0..--scenes - 1: e.g. the pairs an earlier search left undecided, again at a larger budget."""
    scene_seed: int = EVAL_SCENE_SEED
    """Run seed of the scenes (docs/data.md): 10 000, vlc-actor's evaluation scenes, never a training scene."""
    objectives: tuple[str, ...] = OBJECTIVES
    """What to maximise: critic (mean of score_t - score_0), critic+sparse (+ 50 x success per step), dense (Meta-World's reward), random (uniform plans, judged by the critic), sparse (50 x success per step alone: what a sparse-only actor is paid; physics only; a search with it beside critic+sparse shows what the critic adds to finding a success)."""
    search: Annotated[SearchOptions, tyro.conf.OmitArgPrefixes] = SearchOptions()
    """How each search runs: its plans, CMA-ES and rollouts (the search options below)."""
    budgets: tuple[int, ...] = (2, 5)
    """Generation counts at which results are also read (the last must be --generations)."""
    seed: int = 0
    """Seed of the searches."""
    keep_plans: int = 8
    """Mined plans kept per pair in the output (non-solutions above the expert, successes found)."""
    out: pathlib.Path = pathlib.Path("runs/optimize")
    """Each critic's pairs go to OUT/NAME/pairs.jsonl (a rerun skips the pairs already there) and its contact sheet to OUT/NAME/contact-sheet.png."""
    summary: pathlib.Path | None = None
    """The summary JSON (default OUT/summary.json): this critic's entry replaces its old one, other critics' stay."""
    sheet: bool = True
    """Draw the contact sheet: each task's first scene, the frames of every objective's optimum and the expert."""
    progress: bool = True
    """Show a progress bar."""

    def __post_init__(self) -> None:
        for task in self.tasks:
            caption_of(task)  # an unknown task: ValueError naming close matches
        unknown = [o for o in self.objectives if o not in OBJECTIVES]
        if unknown or not self.objectives:
            raise ValueError(f"unknown objectives {unknown}; choose from {', '.join(OBJECTIVES)}")
        if not self.tasks or self.scenes < 1:
            raise ValueError("--tasks needs a task and --scenes must be >= 1")
        if self.keep_plans < 0:
            raise ValueError("--keep-plans must be >= 0")
        generations = self.search.generations
        if not self.budgets or self.budgets[-1] != generations or list(self.budgets) != sorted(set(self.budgets)):
            raise ValueError(f"--budgets must rise and end at --generations ({generations}), got {self.budgets}")
        self.pair_list()  # a malformed TASK:N or an unknown task: a clear error now
        self.training_tasks()  # no checkpoint there: a clear error now, not after starting a server

    def pair_list(self) -> list[tuple[str, int]]:
        """The (task, scene number) pairs to search, in order: --pairs, else every task of --tasks on scenes 0..--scenes - 1."""
        if not self.pairs:
            return [(t, n) for t in self.tasks for n in range(self.scenes)]
        chosen = []
        for text in self.pairs:
            task, _, number = text.rpartition(":")
            if not task or not number.isdigit():
                raise ValueError(f"--pairs takes TASK:N (a scene number >= 0), got {text!r}")
            caption_of(task)  # an unknown task: ValueError naming close matches
            chosen.append((task, int(number)))
        return list(dict.fromkeys(chosen))

    @property
    def searched_tasks(self) -> tuple[str, ...]:
        """The tasks of the pairs searched, in their first pair's order."""
        return tuple(dict.fromkeys(t for t, _ in self.pair_list()))

    def training_tasks(self) -> tuple[str, ...]:
        try:
            return tuple(checkpoint_files.read_config(self.checkpoint).tasks)
        except checkpoint_files.CheckpointError as err:
            raise ValueError(f"cannot read the checkpoint {self.checkpoint}: {err}") from None

    @property
    def critic_name(self) -> str:
        return self.name or self.checkpoint.name

    @property
    def task_set(self) -> str:
        """in-domain (the critic trained on every task searched), held-out (on none) or mixed."""
        trained = set(self.training_tasks())
        seen = [t in trained for t in self.searched_tasks]
        return "in-domain" if all(seen) else "held-out" if not any(seen) else "mixed"

    @property
    def summary_path(self) -> pathlib.Path:
        return self.summary or self.out / "summary.json"
