"""The options of `vlc-bench rl --rewards vlc-loop` (torch-free, as every bench's options)."""

from __future__ import annotations

import dataclasses
import pathlib

from vlc_trainer.loop_cli import RoundSettings


@dataclasses.dataclass(frozen=True, kw_only=True)
class LoopBench(RoundSettings):
    """The closed loop of each vlc-loop run: its own vlc-server (--publish-episodes) and vlc-loop, whose round
    (every --loop.* of vlc-loop's round settings: --loop.steps-per-round, --loop.lr, --loop.gate-margin, ...) it holds."""

    data: tuple[pathlib.Path, ...] = ()
    """Offline data for vlc-loop, rendered as the critics' frames (required with --rewards vlc-loop); only each critic's own training tasks are read from it."""
    ring: int = 128
    """vlc-loop --ring: on-policy episodes kept (one caption a run): 128 holds all of a 20 000-step run's, so every stored transition can be relabelled."""
    relabel: bool = True
    """vlc-loop --relabel: rewrite the actor's stored rewards with each published critic."""
    episodes_per_round: int = 10
    """vlc-loop --episodes-per-round."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if min(self.ring, self.episodes_per_round) < 1:
            raise ValueError("--loop.ring and --loop.episodes-per-round must be >= 1")
