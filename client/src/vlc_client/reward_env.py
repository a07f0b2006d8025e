"""A Gymnasium wrapper that turns any env with a camera into a VLC-rewarded env.

    env = VLCRewardEnv(env, client, caption="open the drawer", render=metaworld_camera(env, spec))
    obs, info = env.reset()
    obs, reward, terminated, truncated, info = env.step(action)
    # reward = w_vlc * scaled(r_vlc) + w_sparse * success;   info["vlc_raw_reward"] = r_vlc
    # normalize=False: w_vlc * r_vlc + w_sparse * success, and NormalizeVLCReward(env) scales it

r_vlc comes from the critic over the bus: score_t - score_0, with step 0 the frame right
after reset, so every episode starts from 0 whatever its initial state scores (the paper's
offset, App. C.2). The scaling is Gymnasium's `NormalizeReward` logic (divide by the running
standard deviation of the discounted return, so its moving average has variance about
(1 - gamma)^2), applied to the VLC term only, as the paper describes. The official RL code
(github.com/reginald-mclean/vlc_rl, sac_jax.py) makes offset, Gymnasium scaling and an added
constant three separate switches, and its offset switch is documented as "use the values at
the 12th step" (the first full 12-frame window) rather than step 0; we always offset by
step 0, the contract of the bus. The scaling is `normalize=True` (vlc-actor's) or the
`NormalizeVLCReward` wrapper over an unscaled env (`gymnasium.make("vlc/<task>")`).
Weights: 1 and 50 (the paper's).

Needs the `sim` extra (gymnasium); the core client does not.
"""

from __future__ import annotations

import collections
import concurrent.futures
import dataclasses
import itertools
import logging
import math
import time
import uuid
from collections.abc import Callable
from typing import Any, Literal

import gymnasium as gym
import numpy as np

from vlc_client.camera_thread import CameraThread, flatten
from vlc_client.phase_clock import PhaseClock
from vlc_client.reward_client import LOST, NoServerError, RewardClient
from vlc_client.reward_weights import W_SPARSE, W_VLC

log = logging.getLogger("vlc.env")


def held_after_success(raw: np.ndarray, success: np.ndarray) -> np.ndarray:
    """Steps 1..T's critic terms (T,) held from the first step whose success (T,) is set on
    (`after_success="hold"`); unchanged where none is. A new array either way."""
    out = np.array(raw, copy=True)  # (T,)
    if np.any(success):
        first = int(np.argmax(success))
        out[first:] = out[first]
    return out


class RunningMeanStd:
    """Mean and variance of a stream, merged batch-wise (Chan et al.), starting from a tiny prior."""

    def __init__(self, epsilon: float = 1e-4) -> None:
        self.mean, self.var, self.count = 0.0, 1.0, epsilon

    def update(self, x: float) -> None:
        delta = x - self.mean
        total = self.count + 1
        self.mean += delta / total
        # Merge (count, var) with a batch of one value (variance 0).
        self.var = (self.var * self.count + delta * delta * self.count / total) / total
        self.count = total


class ReturnScaler:
    """Gymnasium's reward normalisation: r / std(discounted return), statistics kept running."""

    def __init__(self, gamma: float = 0.99, epsilon: float = 1e-8) -> None:
        self.gamma, self.epsilon = gamma, epsilon
        self.returns = RunningMeanStd()
        self._discounted = 0.0

    def __call__(self, reward: float, terminated: bool) -> float:
        self._discounted = self._discounted * self.gamma * (1.0 - float(terminated)) + reward
        self.returns.update(self._discounted)
        return self.scale(reward)

    def scale(self, reward):
        """`reward` (a float or an array) divided as the statistics stand now, without updating them."""
        return reward / math.sqrt(self.returns.var + self.epsilon)

    def state(self) -> dict[str, float]:
        """The running statistics, for a run's checkpoint (vlc_client.actor.checkpoint)."""
        r = self.returns
        return {"mean": r.mean, "var": r.var, "count": r.count, "discounted": self._discounted}

    def restore(self, state: dict[str, float]) -> None:
        self.returns.mean, self.returns.var, self.returns.count = state["mean"], state["var"], state["count"]
        self._discounted = state["discounted"]


def metaworld_camera(env: gym.Env, spec) -> Callable[[], np.ndarray]:
    """Frames of a Meta-World env through the renderer shared with datagen (same camera, flags, size)."""
    import mujoco

    from vlc_client.sim.render import FrameRenderer

    renderer = FrameRenderer(env.unwrapped.model, spec)

    def frame() -> np.ndarray:
        # A v3 reset can leave bodies moved without a forward pass (see sim.env.reset_to_scene).
        mujoco.mj_forward(env.unwrapped.model, env.unwrapped.data)
        return renderer.render(env.unwrapped.data)

    frame.close = renderer.close  # type: ignore[attr-defined]
    return frame


@dataclasses.dataclass(frozen=True)
class PendingReward:
    """A pipelined step whose critic reward is still on its way."""

    future: concurrent.futures.Future
    success: bool
    terminated: bool
    env_reward: float
    info: dict[str, Any]

    def done(self) -> bool:
        return self.future.done()


class VLCRewardEnv(gym.Wrapper):
    """Rewards from vlc-server: one observation per env step, answered before `step` returns.

    `render` is the camera: a callable giving the current frame, or a `CameraThread`, with
    which `step_pipelined` returns as soon as the env has stepped and the frame is rendered and
    sent on the camera's thread meanwhile (the next step or reset waits for it, and so must
    anything else that moves the simulator: `finish_frames()`). `clock.seconds` adds up the
    time spent in each part of a step and `answer_seconds` the answers' time in the server and on the
    round trip (over `answers` answers), for profiling; `info` stays free of timings, so that
    a seeded episode's infos repeat (Gymnasium's check_env).

    When the critic goes away (its server killed or restarted, a new checkpoint deployed) and
    `on_server_loss="wait"` (the default): the step in flight returns with `truncated=True` and
    `info["vlc_server_lost"]`, its critic term held at the episode's last answer (no server
    knows the episode's earlier frames any more, so it cannot be scored, and is not answered
    twice); the next `reset` waits for a server, at most `server_wait_s` (then NoServerError),
    and starts a fresh episode whose rewards are offset by its own step 0 as always.
    `server_losses` counts the episodes so ended and `server_wait_total_s` the seconds waited.
    `on_server_loss="raise"` raises NoServerError or RewardTimeout from the step instead.
    `step_pipelined` and `resolve` leave a loss to their caller (vlc-actor's --on-server-loss).
    """

    def __init__(
        self,
        env: gym.Env,
        client: RewardClient,
        caption: str,
        *,
        render: Callable[[], np.ndarray] | None = None,
        w_vlc: float = W_VLC,
        w_sparse: float = W_SPARSE,
        normalize: bool = True,
        gamma: float = 0.99,
        episode_prefix: str | None = None,
        on_server_loss: Literal["wait", "raise"] = "wait",
        server_wait_s: float = 600.0,
        after_success: Literal["score", "hold"] = "score",
        closing: tuple = (),
    ) -> None:
        """`on_server_loss`: what `step` and `reset` do when the critic goes away ("wait" for a
        server for up to `server_wait_s`, "raise" NoServerError or RewardTimeout at once; the
        class docstring has the details). `after_success`: the critic's term after the episode's
        first success, "score" (the critic's score of the video so far, the paper's) or "hold"
        (held at its value at the first success). `closing`: what `close()` closes after the env
        (a camera, a client and session opened for it)."""
        super().__init__(env)
        if not caption:
            raise ValueError("a VLC-rewarded env needs a caption: the task in words")
        if on_server_loss not in ("wait", "raise"):
            raise ValueError(f"on_server_loss must be 'wait' or 'raise', got {on_server_loss!r}")
        if after_success not in ("score", "hold"):
            raise ValueError(f"after_success must be 'score' or 'hold', got {after_success!r}")
        # The critic was trained on successes that end at their first success (vlc-datagen), so its
        # score of a video that goes on past one falls, even while the success holds ("hold" keeps it).
        self.after_success, self._held_raw = after_success, None
        if server_wait_s < 0:
            raise ValueError(f"server_wait_s must be >= 0, got {server_wait_s}")
        self.on_server_loss, self.server_wait_s = on_server_loss, server_wait_s
        # Critic losses met (episodes ended at the lost step) and the seconds spent waiting for a server.
        self.server_losses, self.server_wait_total_s = 0, 0.0
        self._last_raw, self._last_score = 0.0, 0.0  # this episode's last critic answer, held over a loss
        self.client, self.caption = client, caption
        self.render_frame = render or env.render
        self.camera_thread = render if isinstance(render, CameraThread) else None
        # Seconds in: env (the wrapped env's step), render (the camera, on this thread),
        # camera_wait (waiting for the camera's thread), send (encoding and publishing).
        self.clock = PhaseClock()
        # The answers had, and the seconds they spent inside the server and on the round trip.
        self.answers, self.answer_seconds = 0, collections.Counter()
        self.w_vlc, self.w_sparse = w_vlc, w_sparse
        self.scaler = ReturnScaler(gamma) if normalize else None
        self._prefix = episode_prefix or f"{client.actor_id}-{uuid.uuid4().hex[:8]}"
        self._episodes = itertools.count()
        self.episode_id = ""
        self.t = 0
        self._closing = closing

    def close(self) -> None:
        self.finish_frames()
        super().close()
        for resource in self._closing:
            resource.close()
        self._closing = ()

    def finish_frames(self) -> None:
        """Wait until the camera's thread has rendered every frame asked of it (nothing to do
        with a plain camera): the simulator may move again."""
        if self.camera_thread is not None:
            with self.clock("camera_wait"):
                self.camera_thread.finish()

    def _env_step(self, action) -> tuple:
        self.finish_frames()
        with self.clock("env"):
            return self.env.step(action)

    def _frame(self) -> np.ndarray:
        with self.clock("render"):
            return self.render_frame()

    def _count(self, answer) -> None:
        self.answers += 1
        self.answer_seconds["server"] += answer.server_us / 1e6
        self.answer_seconds["round_trip"] += answer.latency_s

    def reset(self, **kwargs) -> tuple[Any, dict[str, Any]]:
        self.finish_frames()
        obs, info = self.env.reset(**kwargs)
        frame, lost_since = self._frame(), None
        while True:  # a lost critic: wait for a server, then this frame is step 0 of a fresh episode id
            self.episode_id, self.t = f"{self._prefix}-{next(self._episodes)}", 0
            try:
                answer = self.client.reward(self.episode_id, 0, frame, self.caption)
                break
            except LOST as err:
                lost_since = lost_since or time.monotonic()
                self._wait_for_server(err, lost_since)
        self._count(answer)
        self._last_raw, self._last_score, self._held_raw = 0.0, answer.score, None
        info = {**info, "vlc_score": answer.score, "vlc_episode": self.episode_id}
        return obs, info

    def step(self, action) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, env_reward, terminated, truncated, info = self._env_step(action)
        self.t += 1
        success = bool(info.get("success", False))
        try:
            answer = self.client.reward(
                self.episode_id, self.t, self._frame(), self.caption, last=terminated or truncated, success=success
            )
        except LOST as err:
            if self.on_server_loss == "raise":
                raise
            # This step's score went with its server and no other knows the episode's frames:
            # the episode ends here (truncated), its critic term held at the last answer's.
            self.server_losses += 1
            log.warning("vlc env: lost the critic at step %d of %s (%s); the episode ends here", self.t,
                        self.episode_id, err)  # fmt: skip
            reward, info = self.combine(self._last_raw, self._last_score, success, terminated, env_reward, info)
            return obs, reward, terminated, True, {**info, "vlc_server_lost": True}
        reward, info = self.combine(answer.reward, answer.score, success, terminated, env_reward, info)
        info["model_version"] = answer.model_version
        self._count(answer)
        self._last_raw, self._last_score = answer.reward, answer.score
        return obs, reward, terminated, truncated, info

    def _wait_for_server(self, err: Exception, lost_since: float) -> None:
        """on_server_loss="wait": until a server's token is seen, at most server_wait_s after
        `lost_since` (a killed server's token outlives it, so the reset may try it again)."""
        if self.on_server_loss == "raise":
            raise err
        started = time.monotonic()
        log.warning("vlc env: lost the critic (%s); waiting up to %g s for a server", err, self.server_wait_s)
        try:
            while True:
                if time.monotonic() - lost_since >= self.server_wait_s:
                    raise NoServerError(f"no vlc-server came back on namespace {self.client.namespace!r} within "
                                        f"{self.server_wait_s:g} s (on_server_loss='wait'): {err}") from err  # fmt: skip
                if self.client.servers():
                    return
                time.sleep(0.1)
        finally:
            self.server_wait_total_s += time.monotonic() - started

    def step_pipelined(self, action) -> tuple[Any, PendingReward, bool, bool, dict[str, Any]]:
        """Step without waiting for the critic: the reward comes later, from `resolve`.

        Off-policy learners (SAC) need not wait: store the transition now and fill in its
        reward when it arrives. Resolve pending rewards in step order, since the scaling
        keeps a running discounted return.
        """
        obs, env_reward, terminated, truncated, info = self._env_step(action)
        self.t += 1
        success = bool(info.get("success", False))
        episode, t, last = self.episode_id, self.t, terminated or truncated
        if self.camera_thread is not None:  # rendered and sent there, while the caller goes on
            job = self.camera_thread.submit(
                lambda frame: self.client.submit(episode, t, frame, self.caption, last=last, success=success)
            )
            future = flatten(job)
        else:
            frame = self._frame()
            with self.clock("send"):
                future = self.client.submit(episode, t, frame, self.caption, last=last, success=success)
        return obs, PendingReward(future, success, terminated, float(env_reward), info), terminated, truncated, info

    def resolve(self, pending: PendingReward, timeout: float | None = None) -> tuple[float, dict[str, Any]]:
        """The reward of a pipelined step (waits for it if needed); call in step order."""
        answer = pending.future.result(timeout=self.client.timeout if timeout is None else timeout)
        reward, info = self.combine(
            answer.reward, answer.score, pending.success, pending.terminated, pending.env_reward, pending.info
        )
        info["model_version"] = answer.model_version
        self._count(answer)
        return reward, info

    def rewards_for(self, scores: np.ndarray, success: np.ndarray) -> np.ndarray:
        """Steps 1..T's rewards from an episode's per-step scores (T + 1,) and successes (T,), as
        `combine` gives them, but with the scaler as it stands now and not updated: for a relabel
        under a newer critic (`vlc_client.actor.relabelling`)."""
        raw = np.asarray(scores[1:], np.float64) - float(scores[0])  # (T,): score_t - score_0
        if self.after_success == "hold":
            raw = held_after_success(raw, success)  # (T,): as `combine` holds it
        scaled = self.scaler.scale(raw) if self.scaler is not None else raw  # (T,)
        return (self.w_vlc * scaled + self.w_sparse * np.asarray(success, np.float64)).astype(np.float32)  # (T,)

    def combine(
        self, raw: float, score: float, success: bool, terminated: bool, env_reward: float, info: dict[str, Any]
    ) -> tuple[float, dict[str, Any]]:
        """The reward arithmetic, on its own so that it can be checked on known numbers."""
        if self.after_success == "hold":
            if self._held_raw is not None:
                raw = self._held_raw
            elif success:
                self._held_raw = raw  # steps resolve in order within an episode, and all before the next
        scaled = self.scaler(raw, terminated) if self.scaler is not None else raw
        reward = self.w_vlc * scaled + self.w_sparse * float(success)
        info = {
            **info,
            "vlc_raw_reward": raw,
            "vlc_score": score,
            "vlc_reward": scaled,
            "sparse_reward": float(success),
            "env_reward": float(env_reward),
        }
        return float(reward), info


class NormalizeVLCReward(gym.Wrapper):
    """The paper's scaling, added over an unscaled VLC-rewarded env (`gymnasium.make("vlc/<task>")`
    is one) as Gymnasium's `NormalizeReward` is added over any env, but of the critic's term only:
    reward = w_vlc * r_vlc / std(discounted r_vlc return) + w_sparse * success, the statistics
    running over every step it sees. The same ReturnScaler as `VLCRewardEnv(normalize=True)`,
    which vlc-actor uses because its pipelined rewards arrive after the step.

    The env underneath stays a plain function of its seed and actions, so it passes Gymnasium's
    `check_env`; this wrapper, like `NormalizeReward`, does not (a reward depends on the steps
    before it).
    """

    def __init__(self, env: gym.Env, gamma: float = 0.99, epsilon: float = 1e-8) -> None:
        super().__init__(env)
        if env.get_wrapper_attr("scaler") is not None:
            raise ValueError("the env already scales its VLC reward (made with normalize=True): scaling twice")
        self.scaler = ReturnScaler(gamma, epsilon)
        self.w_vlc, self.w_sparse = env.get_wrapper_attr("w_vlc"), env.get_wrapper_attr("w_sparse")

    def step(self, action) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, _, terminated, truncated, info = self.env.step(action)
        scaled = self.scaler(info["vlc_raw_reward"], terminated)
        reward = self.w_vlc * scaled + self.w_sparse * info["sparse_reward"]
        return obs, float(reward), terminated, truncated, {**info, "vlc_reward": scaled}
