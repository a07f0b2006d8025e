"""The policies that make episodes, and a physics-only rollout that records states.

- `expert`: Meta-World's scripted policy for the task (`metaworld.policies.ENV_POLICY_MAP`).
- `noisy-<p>`: the expert with its action replaced by a uniform random one with
  probability p (VLC paper §4.1 uses p = 0.7 for its failures).
- `expert-stopped`: the expert's own episode cut at a random 50-90% of the steps it needs
  to succeed: an expert-like failure, the same motion without the finish.

Whatever made it, an episode is labelled by the env's own success flag, never by its policy.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # the simulator loads when an episode runs, not when vlc-datagen parses its arguments
    from metaworld.sawyer_xyz_env import SawyerXYZEnv

    from vlc_client.sim.env import SimState

KINDS = ("expert", "noisy", "expert-stopped")
STOP_FRACTION = (0.5, 0.9)


@dataclasses.dataclass(frozen=True)
class PolicySpec:
    kind: str
    noise_prob: float = 0.7

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown policy kind {self.kind!r}; choose one of {', '.join(KINDS)}")
        if not 0.0 <= self.noise_prob <= 1.0:
            raise ValueError(f"noise probability must be in [0, 1], got {self.noise_prob}")

    @property
    def name(self) -> str:
        return f"noisy-{self.noise_prob:g}" if self.kind == "noisy" else self.kind


@dataclasses.dataclass
class Rollout:
    states: list[SimState]  # T + 1: after reset, then after each step
    actions: np.ndarray  # (T, 4) float32
    rewards: np.ndarray  # (T,) float32
    success: np.ndarray  # (T + 1,) bool

    @property
    def length(self) -> int:
        return len(self.actions)

    def cut(self, steps: int) -> Rollout:
        """The first `steps` steps of this rollout."""
        return Rollout(self.states[: steps + 1], self.actions[:steps], self.rewards[:steps], self.success[: steps + 1])


def rollout(
    env: SawyerXYZEnv,
    obs: np.ndarray,
    task: str,
    policy: PolicySpec,
    rng: np.random.Generator,
    max_steps: int,
    stop_on_success: bool,
) -> Rollout:
    """Run one episode from the env's current (just reset) state, physics only, keeping every step's state."""
    from vlc_client.sim.env import SimState
    from vlc_client.sim.rollout import expert_policy, noisy, play

    act = expert_policy(task)
    if policy.kind == "noisy":
        act = noisy(act, policy.noise_prob, rng)
    episode = play(env, obs, act, max_steps, keep=lambda: SimState.capture(env.data), stop_on_success=stop_on_success)
    run = Rollout(episode.kept, episode.actions, episode.rewards, episode.success)
    if policy.kind == "expert-stopped":
        # Where the expert first succeeds (or where it gave up), cut well before that.
        done = int(np.argmax(run.success)) if run.success.any() else run.length
        run = run.cut(max(1, int(rng.uniform(*STOP_FRACTION) * done)))
    return run
