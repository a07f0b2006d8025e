"""Open-loop plans in Meta-World's action space, and the searches over them.

A plan is `segments` actions, each held for `hold` env steps: a vector of `segments x 4`
numbers in [-1, 1] (Meta-World's action: the end effector's xyz move and the gripper), so the
default 5 x 20 plan is a 100-step episode in 20 dimensions. Held actions are the simplest
parameterization in which the scripted tasks' motions fit (reach, push, close), and small
enough that CMA-ES learns its covariance within a few generations.

Searches are ask/tell over one population at a time, maximising:

- `CMASearch`: CMA-ES (the `cmaes` package, Hansen's update with box bounds), started at the
  zero action with step size `sigma`;
- `RandomSearch`: the same number of plans drawn uniformly from the box, never updated: what
  search buys over luck.

Both are seeded, so the same seed asks for the same plans while the values told agree: two
objectives that agree until some plan succeeds (critic, critic + sparse) share those rollouts.
"""

from __future__ import annotations

import dataclasses

import numpy as np

ACTION_DIM = 4  # Meta-World: dx, dy, dz, gripper


@dataclasses.dataclass(frozen=True)
class PlanSpace:
    """`segments` actions, each held `hold` steps."""

    segments: int = 5
    hold: int = 20

    def __post_init__(self) -> None:
        if self.segments < 1 or self.hold < 1:
            raise ValueError(f"a plan needs >= 1 segment of >= 1 step, got {self.segments} x {self.hold}")

    @property
    def dim(self) -> int:
        return self.segments * ACTION_DIM

    @property
    def steps(self) -> int:
        return self.segments * self.hold

    def actions(self, plan: np.ndarray) -> np.ndarray:
        """The env actions of `plan` (dim,): (steps, 4) float32, each segment's action repeated."""
        if plan.shape != (self.dim,):
            raise ValueError(f"a plan of this space has shape ({self.dim},), got {plan.shape}")
        held = np.clip(plan, -1.0, 1.0).reshape(self.segments, ACTION_DIM)  # (K, 4)
        return np.repeat(held, self.hold, axis=0).astype(np.float32)  # (K * hold, 4)


class CMASearch:
    """CMA-ES over a PlanSpace, maximising what `tell` is given."""

    def __init__(self, space: PlanSpace, population: int, seed: int, sigma: float = 0.5) -> None:
        from cmaes import CMA

        self.population = population
        bounds = np.tile([-1.0, 1.0], (space.dim, 1))  # (dim, 2)
        self._cma = CMA(mean=np.zeros(space.dim), sigma=sigma, bounds=bounds, seed=seed, population_size=population)

    def ask(self) -> list[np.ndarray]:
        return [self._cma.ask() for _ in range(self.population)]

    def tell(self, plans: list[np.ndarray], values: list[float]) -> None:
        self._cma.tell([(plan, -value) for plan, value in zip(plans, values, strict=True)])  # cmaes minimises


class RandomSearch:
    """Uniform plans in the box, `population` at a time; `tell` changes nothing."""

    def __init__(self, space: PlanSpace, population: int, seed: int) -> None:
        self.space, self.population = space, population
        self._rng = np.random.default_rng(seed)

    def ask(self) -> list[np.ndarray]:
        return list(self._rng.uniform(-1.0, 1.0, size=(self.population, self.space.dim)))

    def tell(self, plans: list[np.ndarray], values: list[float]) -> None:
        pass
