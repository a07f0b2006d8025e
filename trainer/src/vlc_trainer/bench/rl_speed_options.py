"""The options of `vlc-bench rl-speed` (torch-free, as every bench's options)."""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Literal

from vlc_client.actor.sac_config import SACConfig
from vlc_client.tasks import caption_of
from vlc_service.checkpoint_files import default_checkpoint


@dataclasses.dataclass(frozen=True)
class RLSpeedBench:
    """Env steps per wall-clock second of VLC + sparse runs as `vlc-bench rl` runs them, old settings vs new."""

    task: str = "door-close-v3"
    """Meta-World task of every run."""
    steps: int = 3000
    """Environment steps per run: the rl protocol's proportions at a smaller budget (below)."""
    learning_starts: int = 300
    """Random steps before the first update (10%, as 2000 of the protocol's 20 000)."""
    eval_every: int = 1500
    """Evaluate every this many steps (10 episodes of 200 steps per 2000, as in the protocol: one
    evaluation step per training step)."""
    eval_episodes: int = 10
    """Episodes per evaluation; with --eval-every and --episode-steps, as many eval steps as training steps."""
    episode_steps: int = 200
    """Episode length."""
    settings: tuple[Literal["before", "after"], ...] = ("before", "after")
    """Which settings to run: before (the frame rendered in the actor's loop, between env step and
    update) and after (the current defaults of vlc-bench rl)."""
    runs: tuple[int, ...] = (1, 2)
    """How many runs at a time (each case is its own vlc-bench rl call with one server)."""
    repeats: int = 1
    """Repeats of every case, interleaved (the median is reported)."""
    sac: SACConfig = SACConfig()
    """SAC hyper-parameters of every run (vlc-actor's --sac.*)."""
    checkpoint: pathlib.Path = default_checkpoint()
    """The critic (default: the shipped models/vlc-mw50)."""
    out: pathlib.Path = pathlib.Path("runs/bench-rl-speed")
    """Where the runs and the full report (report.json: every run's profile) go."""
    json_out: pathlib.Path | None = None
    """Also write {"one_run": {"before": ., "after": .}, "two_runs": {...}} here, e.g. docs/bench-rl-speed.json."""
    report_only: bool = False
    """Run nothing: the tables (and --json-out) again from OUT/report.json."""
    resume: bool = True
    """Keep the cases OUT/report.json already holds (same run settings) and run only the repeats it lacks."""

    def __post_init__(self) -> None:
        caption_of(self.task)
        if min(self.steps, self.episode_steps, self.eval_episodes, self.repeats, *self.runs) < 1:
            raise ValueError("--steps, --episode-steps, --eval-episodes, --repeats and --runs must be >= 1")
        if not 0 < self.learning_starts < self.steps:
            raise ValueError("--learning-starts must be in 1..--steps - 1")
        if not self.settings or not self.runs:
            raise ValueError("--settings and --runs need at least one value each")
