"""The options of `vlc-bench rl-speed` (torch-free, as every bench's options)."""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Annotated, Literal

import tyro

from vlc_client.actor.sac_config import SACConfig
from vlc_client.tasks import caption_of
from vlc_service.checkpoint_files import default_checkpoint
from vlc_trainer.bench.rl_protocol import RLProtocol


@dataclasses.dataclass(frozen=True)
class RLSpeedBench:
    """Env steps per wall-clock second of VLC + sparse runs as `vlc-bench rl` runs them, old settings vs new."""

    task: str = "door-close-v3"
    """Meta-World task of every run."""
    protocol: Annotated[RLProtocol, tyro.conf.OmitArgPrefixes] = RLProtocol(steps=3000, learning_starts=300,
                                                                             eval_every=1500)  # fmt: skip
    """Every run's budget (--steps, --learning-starts, --eval-every, --eval-episodes, --episode-steps): the rl protocol's
    proportions at a smaller budget (10% random steps, as 2000 of its 20 000; 10 episodes of 200 steps per 1500, one
    evaluation step per training step)."""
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
        if min(self.repeats, *self.runs) < 1:
            raise ValueError("--repeats and --runs must be >= 1")
        if not 0 < self.protocol.learning_starts < self.protocol.steps:
            raise ValueError("--learning-starts must be in 1..--steps - 1")
        if not self.settings or not self.runs:
            raise ValueError("--settings and --runs need at least one value each")
