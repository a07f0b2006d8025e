"""One episode in a Meta-World env, whatever acts: the loop that datagen, the optimizer and the probe share.

    episode = play(env, obs, expert_policy(task), steps=150, keep=camera, keep_every=4)
    episode.success, episode.rewards, episode.kept  # (T + 1,), (T,), frames after reset and every 4th step

A policy is `(observation, step) -> action`: the scripted expert (`expert_policy`), the expert
with random actions mixed in (`noisy`), a plan (`vlc_trainer.search.plans.PlanSpace.policy`)
or a trained agent (`lambda obs, t: agent.act(obs)`). What an episode keeps besides physics
is the caller's: `keep` is called after the reset and after every `keep_every`-th step (a frame
for a critic, a `SimState` to render later), so physics-only rollouts render nothing.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np

Policy = Callable[[np.ndarray, int], np.ndarray]  # (observation, step) -> action (4,) float32


@dataclasses.dataclass
class Episode:
    actions: np.ndarray  # (T, 4) float32: what the policy did at each step
    rewards: np.ndarray  # (T,) float32: Meta-World's dense reward of each step
    success: np.ndarray  # (T + 1,) bool: the env's flag after reset and after each step
    kept: list[Any]  # (F,): what `keep` returned after reset and after each kept step
    kept_steps: np.ndarray  # (F,) int: the steps `kept` belongs to (0, keep_every, ...)

    @property
    def length(self) -> int:
        return len(self.actions)


def play(env, obs: np.ndarray, policy: Policy, steps: int, keep: Callable[[], Any] | None = None,
         keep_every: int = 1, stop_on_success: bool = False, stop_on_end: bool = False,
         told: Callable[[bool], None] | None = None) -> Episode:  # fmt: skip
    """Run `policy` from the env's current (just reset) state for at most `steps` steps.

    `stop_on_success` ends the episode at the first success, `stop_on_end` when the env says it
    terminated or truncated (a gymnasium time limit); otherwise it runs all `steps`. `told` is
    called with the env's success flag after each step (a policy that acts on it)."""
    if keep_every < 1:
        raise ValueError(f"keep_every must be >= 1, got {keep_every}")
    actions, rewards, success = [], [], [False]
    kept, kept_steps = ([keep()], [0]) if keep is not None else ([], [])
    for t in range(steps):
        action = policy(obs, t)
        obs, reward, terminated, truncated, info = env.step(action)
        actions.append(action)
        rewards.append(float(reward))
        success.append(bool(info.get("success", False)))
        if told is not None:
            told(success[-1])
        if keep is not None and (t + 1) % keep_every == 0:
            kept.append(keep())
            kept_steps.append(t + 1)
        if (stop_on_success and success[-1]) or (stop_on_end and (terminated or truncated)):
            break
    return Episode(np.asarray(actions, np.float32).reshape(-1, 4), np.asarray(rewards, np.float32),
                   np.asarray(success, bool), kept, np.asarray(kept_steps, int))  # fmt: skip


def expert_policy(task: str) -> Policy:
    """Meta-World's scripted policy for `task`, its actions clipped to the env's box."""
    from metaworld.policies import ENV_POLICY_MAP

    expert = ENV_POLICY_MAP[task]()
    return lambda obs, t: np.clip(expert.get_action(obs), -1.0, 1.0).astype(np.float32)


def noisy(policy: Policy, prob: float, rng: np.random.Generator) -> Policy:
    """`policy`, each action replaced with probability `prob` by a uniform one (VLC paper §4.1's failures)."""

    def act(obs: np.ndarray, t: int) -> np.ndarray:
        action = policy(obs, t)  # asked every step, so a stateful policy sees every observation
        if rng.random() < prob:
            action = rng.uniform(-1.0, 1.0, size=4).astype(np.float32)
        return action

    return act
