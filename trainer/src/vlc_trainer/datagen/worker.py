"""One datagen job = one episode: roll out physics only, then render the frames it keeps.

Runs in a spawned worker process (or in-process with one worker). Each process keeps the
envs and renderers of the tasks it saw last, since jobs arrive sorted by task.
"""

from __future__ import annotations

import atexit
import dataclasses
import pathlib
import time
import warnings
import zlib
from collections import OrderedDict

import numpy as np

from vlc_client.sim.env import Scene, SceneBank, bare_env, reset_to_scene
from vlc_client.sim.render import FrameRenderer, RenderSpec
from vlc_client.tasks import caption_of
from vlc_trainer.data.episode import EpisodeRecord, write_episode
from vlc_trainer.datagen.policies import PolicySpec, Rollout, rollout

# Rendering only every k-th step keeps at least this many frames when the episode is long
# enough: two candidates in each of the 12 intervals that training samples from.
MIN_FRAMES = 24


@dataclasses.dataclass(frozen=True)
class Settings:
    """What every job of a run shares."""

    root: pathlib.Path
    render: RenderSpec
    frame_stride: int
    max_steps: int
    stop_on_success: bool


@dataclasses.dataclass(frozen=True)
class Job:
    task: str
    policy: PolicySpec
    index: int
    scene: Scene
    seed: int

    @property
    def episode_id(self) -> str:
        return f"{self.task}/{self.policy.name}-{self.index:05d}"

    @property
    def file(self) -> str:
        return f"episodes/{self.episode_id}.npz"


@dataclasses.dataclass(frozen=True)
class JobResult:
    record: EpisodeRecord
    physics_s: float
    render_s: float


def episode_seed(seed: int, task: str, policy: str, index: int) -> int:
    """A seed of its own for every episode, the same in every process (no `hash()`)."""
    entropy = [seed, zlib.crc32(task.encode()), zlib.crc32(policy.encode()), index]
    return int(np.random.SeedSequence(entropy).generate_state(1)[0])


def frame_steps(length: int, stride: int) -> np.ndarray:
    """Steps to render: 0, k, 2k, ... and always the last one."""
    k = max(1, min(stride, length // MIN_FRAMES))
    return np.unique(np.append(np.arange(0, length + 1, k), length)).astype(np.int32)


class _TaskCache:
    """Per process: the env + renderer of the last few tasks, and the scene bank."""

    def __init__(self, capacity: int = 2) -> None:
        self.capacity = capacity
        self.bank = SceneBank()
        self.entries: OrderedDict[tuple[str, RenderSpec], tuple[object, FrameRenderer]] = OrderedDict()
        self._atexit = False

    def get(self, task: str, spec: RenderSpec):
        key = (task, spec)
        if key not in self.entries:
            env = bare_env(task)
            self.entries[key] = (env, FrameRenderer(env.model, spec))
            if not self._atexit:
                # After MuJoCo's own exit hook (which terminates EGL) exists, so this runs first.
                atexit.register(self.close)
                self._atexit = True
            while len(self.entries) > self.capacity:
                self._drop(next(iter(self.entries)))
        self.entries.move_to_end(key)
        return self.entries[key]

    def _drop(self, key) -> None:
        env, renderer = self.entries.pop(key)
        renderer.close()
        env.close()

    def close(self) -> None:
        while self.entries:
            self._drop(next(iter(self.entries)))


_cache: _TaskCache | None = None


def run_job(job: Job, settings: Settings) -> JobResult:
    global _cache
    if _cache is None:
        _cache = _TaskCache()
        # The scripted policies warn about their own gains on every call.
        warnings.filterwarnings("ignore", message="Constant\\(s\\) may be too high")
    env, renderer = _cache.get(job.task, settings.render)
    rng = np.random.default_rng(job.seed)

    start = time.perf_counter()
    obs = reset_to_scene(env, _cache.bank, job.scene)
    run: Rollout = rollout(env, obs, job.task, job.policy, rng, settings.max_steps, settings.stop_on_success)
    physics_s = time.perf_counter() - start

    start = time.perf_counter()
    steps = frame_steps(run.length, settings.frame_stride)
    frames = np.empty((len(steps), settings.render.height, settings.render.width, 3), np.uint8)
    for i, step in enumerate(steps):
        run.states[step].restore(env.model, env.data)
        frames[i] = renderer.render(env.data)
    render_s = time.perf_counter() - start

    success_steps = np.flatnonzero(run.success)
    record = EpisodeRecord(
        id=job.episode_id,
        file=job.file,
        task=job.task,
        caption=caption_of(job.task),
        policy=job.policy.name,
        index=job.index,
        success=bool(run.success[-1]),
        length=run.length,
        first_success_step=int(success_steps[0]) if len(success_steps) else None,
        n_frames=len(steps),
        frame_stride=int(steps[1] - steps[0]) if len(steps) > 1 else 1,
        camera=settings.render.camera,
        width=settings.render.width,
        height=settings.render.height,
        seed=job.seed,
        scene_mt1_seed=job.scene.mt1_seed,
        scene_index=job.scene.index,
    )
    arrays = {
        "frames": frames,
        "frame_steps": steps,
        "actions": run.actions,
        "rewards": run.rewards,
        "success": run.success,
        **{key: np.stack([getattr(s, key) for s in run.states]) for key in ("qpos", "qvel", "mocap_pos", "mocap_quat")},
    }
    sha = write_episode(settings.root / job.file, record, arrays)
    return JobResult(dataclasses.replace(record, sha256=sha), physics_s, render_s)


def close() -> None:
    """Release the GL contexts of this process (in-process runs call it when done)."""
    global _cache
    if _cache is not None:
        _cache.close()
        _cache = None
