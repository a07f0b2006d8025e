"""How one search runs, torch-free: the options `vlc-bench optimize` and `vlc-harden` share
(embedded without a prefix, so both keep the flags --segments, --hold, ...)."""

from __future__ import annotations

import dataclasses
from typing import Literal


@dataclasses.dataclass(frozen=True)
class SearchOptions:
    plan_space: Literal["held", "waypoints"] = "held"
    """What a plan's segment is: held (an action held --hold steps, open loop) or waypoints (an end-effector target and gripper command, tracked --hold steps by a P-controller: reaches grasp-and-carry tasks; docs/optimize.md)."""
    segments: int = 5
    """Segments per plan, each lasting --hold steps."""
    hold: int = 20
    """Env steps per segment (a plan lasts segments x hold steps)."""
    population: int = 16
    """Plans per generation of CMA-ES (and per batch of random plans)."""
    generations: int = 5
    """Generations per search: the budget is population x generations plans per objective."""
    sigma: float = 0.5
    """CMA-ES's initial step size (actions are in [-1, 1])."""
    frame_every: int = 4
    """Render and score every Nth step (4: 26 frames of a 100-step plan; the critic's 12-frame windows span the same steps as at every step)."""
    workers: int = 2
    """Rollout processes (spawned), each rendering and sending its frames to the one server."""
    server_threads: int = 1
    """The server's torch threads."""

    def __post_init__(self) -> None:
        if min(self.segments, self.hold, self.generations, self.frame_every, self.server_threads) < 1:
            raise ValueError("--segments, --hold, --generations, --frame-every and --server-threads must be >= 1")
        if self.population < 2 or self.workers < 0:
            raise ValueError(f"--population must be >= 2 and --workers >= 0, got {self.population}, {self.workers}")

    @property
    def space(self):
        from vlc_trainer.search.plans import PlanSpace

        return PlanSpace(self.segments, self.hold, self.plan_space)

    def settings(self, budgets: tuple[int, ...], seed: int):
        """The search's own settings, its results read after each generation count in `budgets`."""
        from vlc_trainer.search.search import SearchSettings

        return SearchSettings(self.space, self.population, self.generations, self.sigma, budgets, seed)

    @property
    def description(self) -> str:
        return f"{self.plan_space} plans of {self.segments} segments x {self.hold} steps"
