"""Meta-World v3 envs by task name, on scenes that reproduce, and their saved states.

Scenes. `env.reset(seed=s)` on a v3 env does not reproduce a scene; a fixed
`metaworld.Task` does (docs/design.md). `MT1(task, seed=s)` yields 50 of them, so scene number
`n` of a run seeded `seed` is task `n % 50` of `MT1(task, seed=seed * SEED_STRIDE + n // 50)`:
the same number gives the same initial state in every process, and building one MT1
(about 0.5 s) serves 50 scenes.

States. A `SimState` (qpos, qvel, mocap pose) restored into the env of the same scene gives
the same frame as the live step did, so rollouts can run physics only and render afterwards.
"""

from __future__ import annotations

import dataclasses
from collections import OrderedDict
from typing import Any

import gymnasium as gym
import metaworld
import mujoco
import numpy as np
from metaworld.env_dict import ALL_V3_ENVIRONMENTS
from metaworld.sawyer_xyz_env import SawyerXYZEnv

from vlc_client.tasks import caption_of

SCENES_PER_SEED = 50  # metaworld's _N_GOALS: the tasks one MT1 yields
SEED_STRIDE = 100_000  # scene blocks of different run seeds never overlap below 5M scenes
GOAL = slice(36, 39)  # the goal's coordinates in a v3 observation


@dataclasses.dataclass(frozen=True)
class Scene:
    """One reproducible initial state: task `index` of `MT1(task, seed=mt1_seed)`."""

    task: str
    mt1_seed: int
    index: int

    @classmethod
    def numbered(cls, task: str, seed: int, number: int) -> Scene:
        """Scene `number` (0, 1, ...) of a run seeded `seed`."""
        if not 0 <= number < SEED_STRIDE * SCENES_PER_SEED:
            raise ValueError(f"scene number {number} out of range")
        block, index = divmod(number, SCENES_PER_SEED)
        return cls(task, seed * SEED_STRIDE + block, index)


class SceneBank:
    """Builds `metaworld.Task`s for scenes, keeping the last few MT1 benchmarks."""

    def __init__(self, capacity: int = 4) -> None:
        self._capacity = capacity
        self._tasks: OrderedDict[tuple[str, int], list[metaworld.Task]] = OrderedDict()

    def task(self, scene: Scene) -> metaworld.Task:
        key = (scene.task, scene.mt1_seed)
        if key not in self._tasks:
            caption_of(scene.task)  # a clear error for an unknown name
            self._tasks[key] = metaworld.MT1(scene.task, seed=scene.mt1_seed).train_tasks
            while len(self._tasks) > self._capacity:
                self._tasks.popitem(last=False)
        self._tasks.move_to_end(key)
        return self._tasks[key][scene.index]


def bare_env(task: str) -> SawyerXYZEnv:
    """Meta-World's own v3 env of `task`, no scene set yet: call `reset_to_scene` (datagen, actors)."""
    caption_of(task)
    return ALL_V3_ENVIRONMENTS[task]()


def make_env(task: str, seed: int = 0) -> MetaWorldEnv:
    """A v3 env of `task` that resets like any Gymnasium env: scene 0, 1, 2, ... of run `seed`."""
    return MetaWorldEnv(task, seed)


class MetaWorldEnv(gym.Wrapper):
    """A Meta-World v3 env with a default scene sequence and an honest observation space.

    Meta-World needs a scene (`set_task`) before its first reset, and a bare `reset()` then
    replays that one scene. Here each `reset()` moves on to the next scene of the sequence,
    `reset(seed=s)` restarts it at scene 0 of run `s`, and `reset(options={"scene": n})` picks
    scene `n`; `info["scene"]` says which one it was.

    Meta-World's defect, widened here: its declared observation space bounds the goal
    coordinates (obs[36:39]) to [0, 0, 0] (the bounds of its goal-hidden mode), while the
    tasks show the goal there, so every observation lies outside it and Gymnasium's
    `check_env` fails. Those three bounds become the task's `goal_space`, where the goals are
    drawn from.

    This env is the base of any wrappers over it (`unwrapped` is itself), as Gymnasium's and
    Stable-Baselines3's checkers take it: Meta-World's env has a `compute_reward(action, obs)`,
    and SB3 takes any base env with that name for a goal env and fails it. Meta-World's env
    is `metaworld`; its other attributes are read and written through this one as before
    (`env.unwrapped.model`, `env.unwrapped.max_path_length = 20`), and its reward function is
    `env.unwrapped.metaworld.compute_reward`.
    """

    HIDDEN = frozenset({"compute_reward"})  # Meta-World names a checker misreads; under `metaworld`
    # This env's own attributes, declared on the class so that setting them never reaches Meta-World's.
    task: str = ""
    bank: SceneBank | None = None
    run_seed: int = 0
    next_scene: int = 0
    _own_spec: gym.envs.registration.EnvSpec | None = None

    def __init__(self, task: str, seed: int = 0) -> None:
        env = bare_env(task)
        super().__init__(env)
        declared = env.observation_space
        low, high = declared.low.copy(), declared.high.copy()  # (39,) each
        low[GOAL], high[GOAL] = env.goal_space.low, env.goal_space.high
        self.observation_space = gym.spaces.Box(low, high, dtype=declared.dtype)
        self.task = task
        self.bank, self.run_seed, self.next_scene = SceneBank(), seed, 0

    @property
    def unwrapped(self) -> MetaWorldEnv:
        return self

    @property
    def spec(self) -> gym.envs.registration.EnvSpec | None:
        """What gymnasium.make made it from (it sets the base env's spec), else Meta-World's (None)."""
        return self._own_spec if self._own_spec is not None else self.env.spec

    @spec.setter
    def spec(self, value: gym.envs.registration.EnvSpec | None) -> None:
        self._own_spec = value

    @property
    def metaworld(self) -> SawyerXYZEnv:
        """Meta-World's own env (all of its API)."""
        return self.env

    def __getattr__(self, name: str) -> Any:  # only for names this env does not have itself
        env = self.__dict__.get("env")
        if env is None or name.startswith("__") or name in self.HIDDEN:
            where = f"; Meta-World's is env.unwrapped.metaworld.{name}" if name in self.HIDDEN else ""
            raise AttributeError(f"{type(self).__name__} has no attribute {name!r}{where}")
        return getattr(env, name)

    def __setattr__(self, name: str, value: Any) -> None:
        env = self.__dict__.get("env")
        own = name in self.__dict__ or hasattr(type(self), name)
        if env is not None and not own and hasattr(env, name):
            setattr(env, name, value)  # Meta-World's setting, as `env.unwrapped.<name> = ...` always set it
        else:
            super().__setattr__(name, value)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self.run_seed, self.next_scene = seed, 0
        number = int((options or {}).get("scene", self.next_scene))
        scene = Scene.numbered(self.task, self.run_seed, number)
        self.next_scene = number + 1
        obs = reset_to_scene(self.env, self.bank, scene, seed)
        return obs, {"scene": scene}


def reset_to_scene(env: SawyerXYZEnv, bank: SceneBank, scene: Scene, seed: int | None = None) -> np.ndarray:
    """Put `env` in the initial state of `scene`; returns the first observation.

    `seed` only seeds the env's own generator (Gymnasium's contract: Meta-World's `reset` ignores
    its seed, its `seed()` takes it); the scene alone fixes the state.
    """
    if seed is not None:
        env.seed(seed)
    env.set_task(bank.task(scene))
    obs, _ = env.reset()
    # Some v3 resets move bodies in the model (drawer-open moves its drawer) without a
    # forward pass, so the first frame would show the previous scene. Forwarding here makes
    # every frame, the first included, equal to its SimState redrawn later.
    mujoco.mj_forward(env.model, env.data)
    return obs


@dataclasses.dataclass
class SimState:
    """What it takes to redraw a step: joint positions and velocities, and the mocap pose."""

    qpos: np.ndarray  # (nq,)
    qvel: np.ndarray  # (nv,)
    mocap_pos: np.ndarray  # (nmocap, 3)
    mocap_quat: np.ndarray  # (nmocap, 4)

    @classmethod
    def capture(cls, data: mujoco.MjData) -> SimState:
        return cls(data.qpos.copy(), data.qvel.copy(), data.mocap_pos.copy(), data.mocap_quat.copy())

    def restore(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        data.qpos[:] = self.qpos
        data.qvel[:] = self.qvel
        data.mocap_pos[:] = self.mocap_pos
        data.mocap_quat[:] = self.mocap_quat
        mujoco.mj_forward(model, data)
