"""Plans in Meta-World, two ways of reading one vector, and the searches over them.

A plan is `segments` parts of `hold` env steps each: a vector of `segments x 4` numbers in
[-1, 1], so the default 5 x 20 plan is a 100-step episode in 20 dimensions, small enough that
CMA-ES learns its covariance within a few generations. The space's `kind` says what a part is:

- `held`: an action (Meta-World's: the end effector's xyz move and the gripper) held for the
  part's steps. Open loop: the plan alone fixes the actions. The simplest parameterization in
  which the scripted tasks' motions fit (reach, push, close).
- `waypoints`: an end-effector target in the workspace box (`WORKSPACE_LOW`..`WORKSPACE_HIGH`,
  the plan's [-1, 1] mapped onto it) and a gripper command, tracked for the part's steps by a
  proportional controller on the observed hand position, as Meta-World's scripted policies
  move (`action = gain x (target - hand)`, clipped). A held action drifts wherever the contacts
  push the hand; a waypoint gets there, so a grasp-and-carry task (pick, assemble, hook) is a
  few targets, a handful of numbers, instead of a precise sequence of moves.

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

from vlc_client.sim.rollout import Policy

ACTION_DIM = 4  # Meta-World: dx, dy, dz, gripper
PLAN_KINDS = ("held", "waypoints")
# The box a waypoint plan's targets lie in (metres, Meta-World's world frame): the table's reach,
# from the lowest hand height the mocap allows (z 0.05) to above the tallest fixture (a wall's
# button at 0.31), covering every MW50 object and goal of the evaluation scenes. The zero plan
# is the box's centre, a few centimetres from where every episode starts (0, 0.6, 0.2).
WORKSPACE_LOW = np.array([-0.45, 0.40, 0.03])
WORKSPACE_HIGH = np.array([0.45, 0.95, 0.33])
WAYPOINT_GAIN = (
    25.0  # action units per metre of error, the scripted policies' p for a free move (an action of 1 moves 1 cm)
)


@dataclasses.dataclass(frozen=True)
class PlanSpace:
    """`segments` parts of `hold` steps each: held actions, or waypoints tracked (`kind`)."""

    segments: int = 5
    hold: int = 20
    kind: str = "held"

    def __post_init__(self) -> None:
        if self.segments < 1 or self.hold < 1:
            raise ValueError(f"a plan needs >= 1 segment of >= 1 step, got {self.segments} x {self.hold}")
        if self.kind not in PLAN_KINDS:
            raise ValueError(f"unknown plan kind {self.kind!r}; choose from {', '.join(PLAN_KINDS)}")

    @property
    def dim(self) -> int:
        return self.segments * ACTION_DIM

    @property
    def steps(self) -> int:
        return self.segments * self.hold

    def parts(self, plan: np.ndarray) -> np.ndarray:
        """`plan` (dim,) as its segments: (K, 4), clipped to the box."""
        if plan.shape != (self.dim,):
            raise ValueError(f"a plan of this space has shape ({self.dim},), got {plan.shape}")
        return np.clip(plan, -1.0, 1.0).reshape(self.segments, ACTION_DIM)  # (K, 4)

    def actions(self, plan: np.ndarray) -> np.ndarray:
        """A held plan's env actions: (steps, 4) float32, each segment's action repeated."""
        if self.kind != "held":
            raise ValueError("a waypoint plan's actions depend on where the hand is: use policy()")
        return np.repeat(self.parts(plan), self.hold, axis=0).astype(np.float32)  # (K * hold, 4)

    def targets(self, plan: np.ndarray) -> np.ndarray:
        """A waypoint plan's targets in the world: (K, 3) metres, and its grippers are parts[:, 3]."""
        unit = (self.parts(plan)[:, :3] + 1.0) / 2.0  # (K, 3) in [0, 1]
        return WORKSPACE_LOW + unit * (WORKSPACE_HIGH - WORKSPACE_LOW)  # (K, 3)

    def policy(self, plan: np.ndarray) -> Policy:
        """What `plan` does at step t given the observation (whose first 3 numbers are the hand's position)."""
        if self.kind == "held":
            actions = self.actions(plan)  # (T, 4)
            return lambda obs, t: actions[t]
        targets, grippers = self.targets(plan), self.parts(plan)[:, 3]  # (K, 3), (K,)

        def track(obs: np.ndarray, t: int) -> np.ndarray:
            k = min(t // self.hold, self.segments - 1)
            move = np.clip(WAYPOINT_GAIN * (targets[k] - obs[:3]), -1.0, 1.0)  # (3,)
            return np.append(move, grippers[k]).astype(np.float32)  # (4,)

        return track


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
