"""Plans played in Meta-World, rendered as the actors render, scored by a running vlc-server.

    pool = RolloutPool(RolloutSettings(endpoint, namespace, render), workers=2)
    rollouts = pool.run([RolloutJob("door-close-v3", scene, plan), ...])   # in the jobs' order
    rollouts[0].succeeded, rollouts[0].dense_return, rollouts[0].critic_return

A worker (a spawned process: Zenoh hangs in a forked one) keeps one env and one camera per
task and its own Zenoh session. A job plays one plan (or the scripted expert, `plan=None`) from
one scene: physics at every step (Meta-World's success flag and dense reward), a frame after
reset and after every `frame_every`-th step through the critic's render spec, and, when asked,
the frames sent whole to the server's `score` queryable, which answers the score at every
rendered step (the window the streaming server would use). The frames come back only when
asked (`frames=True`: contact sheets, mined episodes), the scores whenever scored.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import multiprocessing
import multiprocessing.util
from typing import Any

import numpy as np

from vlc_client.render_spec import RenderSpec
from vlc_client.sim.env import Scene
from vlc_trainer.search.plans import PlanSpace


@dataclasses.dataclass(frozen=True)
class RolloutSettings:
    """What every worker needs: where the server is, how to render, the plans' shape."""

    endpoint: str
    namespace: str
    render: RenderSpec
    space: PlanSpace = PlanSpace()
    frame_every: int = 4
    timeout_s: float = 120.0


@dataclasses.dataclass(frozen=True)
class RolloutJob:
    task: str
    scene: Scene
    plan: np.ndarray | None  # (dim,); None: the task's scripted expert
    score: bool = True  # send the frames to the critic (False: physics only, no frame rendered)
    frames: bool = False  # return the rendered frames too
    caption: str | None = None  # default: the task's caption


@dataclasses.dataclass
class Rollout:
    success: np.ndarray  # (T + 1,) bool: the env's flag after reset and after each step
    dense: np.ndarray  # (T,) float32: Meta-World's dense reward of each step
    frame_steps: np.ndarray  # (F,) int: the steps rendered (0, frame_every, ..., T)
    scores: np.ndarray | None = None  # (F,) float32: the critic's score at each rendered step
    frames: np.ndarray | None = None  # (F, H, W, 3) uint8
    states: list | None = None  # (F,) SimStates of the rendered steps, with frames

    @property
    def succeeded(self) -> bool:
        return bool(self.success.any())

    @property
    def dense_return(self) -> float:
        return float(self.dense.sum())

    @property
    def critic_return(self) -> float:
        """The actor's critic term, unscaled: the mean of score_t - score_0 over the rendered steps."""
        if self.scores is None:
            raise ValueError("this rollout was not scored")
        return float(np.mean(self.scores - self.scores[0]))

    @property
    def success_share(self) -> float:
        """The share of the steps that end in success (what the sparse term pays, per step)."""
        return float(self.success[1:].mean())

    def summary(self) -> dict[str, Any]:
        out = {"success": self.succeeded, "dense_return": round(self.dense_return, 3)}
        if self.scores is not None:
            out["critic_return"] = round(self.critic_return, 4)
        return out


class RolloutWorker:
    """Plays jobs in this process: one env and camera per task, one Zenoh session."""

    def __init__(self, settings: RolloutSettings) -> None:
        from vlc_client.bus import BusConfig, open_session
        from vlc_client.sim.env import SceneBank

        self.settings = settings
        self.bank = SceneBank()
        self.envs: dict[str, Any] = {}
        self.cameras: dict[str, Any] = {}
        self.session = open_session(BusConfig(connect=(settings.endpoint,)))

    def _env(self, task: str):
        if task not in self.envs:
            from vlc_client.reward_env import metaworld_camera
            from vlc_client.sim.env import bare_env

            env = bare_env(task)
            env.max_path_length = self.settings.space.steps
            self.envs[task], self.cameras[task] = env, metaworld_camera(env, self.settings.render)
        return self.envs[task], self.cameras[task]

    def run(self, job: RolloutJob) -> Rollout:
        from vlc_client.score_query import score_video
        from vlc_client.sim.env import SimState, reset_to_scene
        from vlc_client.sim.rollout import expert_policy, play
        from vlc_client.tasks import caption_of

        space = self.settings.space
        env, camera = self._env(job.task)
        obs = reset_to_scene(env, self.bank, job.scene)
        act = expert_policy(job.task) if job.plan is None else space.policy(np.asarray(job.plan, np.float64))

        def frame_and_state() -> tuple[np.ndarray, Any]:
            return camera(), SimState.capture(env.data) if job.frames else None

        render = job.score or job.frames
        episode = play(env, obs, act, space.steps, keep=frame_and_state if render else None,
                       keep_every=self.settings.frame_every)  # fmt: skip
        rollout = Rollout(episode.success, episode.rewards, episode.kept_steps)
        frames = [frame for frame, _ in episode.kept]
        if job.score:
            caption = job.caption or caption_of(job.task)
            reply = score_video(self.session, self.settings.namespace, np.stack(frames), caption,
                                timeout=self.settings.timeout_s)  # fmt: skip
            rollout.scores = np.asarray(reply.scores, np.float32)  # (F,)
        if job.frames:
            rollout.frames, rollout.states = np.stack(frames), [state for _, state in episode.kept]  # (F, H, W, 3)
        return rollout

    def close(self) -> None:
        for camera in self.cameras.values():
            camera.close()
        self.session.close()


_worker: RolloutWorker | None = None


def _start_worker(settings: RolloutSettings) -> None:
    global _worker
    _worker = RolloutWorker(settings)
    # Close the GL contexts and the session as the worker exits (a spawned child runs no atexit
    # hooks, only multiprocessing's finalizers): left to the garbage collector, EGL complains.
    multiprocessing.util.Finalize(None, _worker.close, exitpriority=10)


def _run_job(job: RolloutJob) -> Rollout:
    assert _worker is not None, "the pool's initializer starts the worker"
    return _worker.run(job)


class RolloutPool:
    """`workers` spawned processes (0: play in this process), each a RolloutWorker."""

    def __init__(self, settings: RolloutSettings, workers: int = 1) -> None:
        self.settings = settings
        self._local = RolloutWorker(settings) if workers == 0 else None
        self._pool = None
        if workers > 0:
            self._pool = concurrent.futures.ProcessPoolExecutor(
                workers, mp_context=multiprocessing.get_context("spawn"), initializer=_start_worker,
                initargs=(settings,),
            )  # fmt: skip

    def run(self, jobs: list[RolloutJob]) -> list[Rollout]:
        """Every job's rollout, in the jobs' order."""
        if self._local is not None:
            return [self._local.run(job) for job in jobs]
        return list(self._pool.map(_run_job, jobs))

    def close(self) -> None:
        if self._local is not None:
            self._local.close()
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)

    def __enter__(self) -> RolloutPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
