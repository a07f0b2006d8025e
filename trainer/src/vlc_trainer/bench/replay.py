"""Policies replayed in Meta-World by `vlc-bench probe` and the scripts that read RL runs.

    act = replay_policy("still", "coffee-button-v3", env)   # or "sparse" with run_dir=runs / "coffee-button-v3-sparse-0"
    episode = replay(env, act, 200, keep=camera, keep_every=4)    # vlc_client.sim.rollout.Episode

The policies: a finished `vlc-actor` run's actor (deterministic), `random` (uniform actions
from the env's action space, as seeded), Meta-World's scripted `expert`, and `still`, the expert until the env says success and a still arm (zero action) after it: the
scripted expert lets some tasks' success go at once (coffee-button), a still arm holds it.
"""

from __future__ import annotations

import json
import pathlib
from typing import Any

import numpy as np

from vlc_client.sim.rollout import Episode

SCRIPTED = ("expert", "still")


def load_policy(run_dir: pathlib.Path, env) -> Any:
    """The actor of a finished vlc-actor run, as an SAC agent (only its actor is loaded)."""
    from safetensors.torch import load_file

    from vlc_client.actor.sac import SAC, SACConfig

    args = json.loads((run_dir / "policy.json").read_text())["args"]
    space = env.action_space
    config = SACConfig(hidden=tuple(args["sac"]["hidden"]))
    agent = SAC(env.observation_space.shape[0], space.shape[0], space.low, space.high, config, seed=0)
    tensors = load_file(str(run_dir / "policy.safetensors"))
    agent.actor.load_state_dict({k.removeprefix("actor."): v for k, v in tensors.items() if k.startswith("actor.")})
    return agent


class StillAfterSuccess:
    """The scripted expert until `told` a success, then zero action (the arm stays where it succeeded)."""

    def __init__(self, task: str) -> None:
        from vlc_client.sim.rollout import expert_policy

        self.expert, self.succeeded = expert_policy(task), False

    def __call__(self, obs: np.ndarray, t: int) -> np.ndarray:
        if t == 0:
            self.succeeded = False  # a new episode
        return np.zeros(4, np.float32) if self.succeeded else self.expert(obs, t)

    def told(self, success: bool) -> None:
        self.succeeded = self.succeeded or success


def run_dir_of(name: str, task: str, runs: pathlib.Path | None, seed: int) -> pathlib.Path | None:
    """Run TASK-NAME-SEED of the vlc-bench rl output `runs` (None for a policy with no run)."""
    from vlc_trainer.bench.options import UNTRAINED, run_name

    return None if name in UNTRAINED or runs is None else runs / run_name(task, name, seed)


def run_policy(name: str, task: str, env, runs: pathlib.Path | None, seed: int):
    """`replay_policy` of `name`, a trained one read from its run in `runs` (`run_dir_of`)."""
    return replay_policy(name, task, env, run_dir_of(name, task, runs, seed))


def replay_policy(name: str, task: str, env, run_dir: pathlib.Path | None = None):
    """`(obs, t) -> action` of a scripted policy (`SCRIPTED`) or of the finished run in `run_dir`."""
    from vlc_client.sim.rollout import expert_policy

    if name == "random":
        space = env.action_space
        return lambda obs, t: space.sample()
    if name == "expert":
        return expert_policy(task)
    if name == "still":
        return StillAfterSuccess(task)
    if run_dir is None or not (run_dir / "policy.safetensors").exists():
        raise ValueError(f"policy {name!r}: no policy.safetensors in {run_dir} (a vlc-bench rl --out's run)")
    agent = load_policy(run_dir, env)
    return lambda obs, t: agent.act(obs, deterministic=True)


def replay(env, act, steps: int, keep=None, keep_every: int = 1) -> Episode:
    """One episode from a fresh reset to the env's time limit, the policy told of each step's success."""
    from vlc_client.sim.rollout import play

    obs, _ = env.reset()
    return play(env, obs, act, steps, keep=keep, keep_every=keep_every, stop_on_end=True,
                told=getattr(act, "told", None))  # fmt: skip


def held_share(success: np.ndarray) -> float | None:
    """(T + 1,) flags -> the share of the steps from the first success on that succeed (None: no success)."""
    if not success.any():
        return None
    return float(success[int(np.argmax(success)) :].mean())
