"""The options of `vlc-bench rl --rewards vlc-loop` (torch-free, as every bench's options)."""

from __future__ import annotations

import dataclasses
import pathlib


@dataclasses.dataclass(frozen=True)
class LoopBench:
    """The closed loop of each vlc-loop run: its own vlc-server (--publish-episodes) and vlc-loop."""

    data: tuple[pathlib.Path, ...] = ()
    """Offline data for vlc-loop, rendered as the critics' frames (required with --rewards vlc-loop); only each critic's own training tasks are read from it."""
    ring: int = 128
    """vlc-loop --ring: on-policy episodes kept (one caption a run): 128 holds all of a 20 000-step run's, so every stored transition can be relabelled."""
    relabel: bool = True
    """vlc-loop --relabel: rewrite the actor's stored rewards with each published critic."""
    episodes_per_round: int = 10
    """vlc-loop --episodes-per-round."""
    steps_per_round: int = 100
    """vlc-loop --steps-per-round."""
    lr: float = 1e-4
    """vlc-loop --lr."""
    gate_margin: float = 0.05
    """vlc-loop --gate-margin."""

    def __post_init__(self) -> None:
        if min(self.ring, self.episodes_per_round, self.steps_per_round) < 1 or self.lr <= 0 or self.gate_margin < 0:
            raise ValueError("--loop.ring, --loop.episodes-per-round, --loop.steps-per-round >= 1, --loop.lr > 0, "
                             "--loop.gate-margin >= 0")  # fmt: skip
