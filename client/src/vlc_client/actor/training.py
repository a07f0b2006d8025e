"""vlc-actor's training loop: SAC stepping one Meta-World task, its reward from the critic over
the bus (--reward vlc) or from the environment, and what it does when the critic goes away.

The cli (vlc_client.actor.cli) parses the flags, builds these parts and saves what they
learnt; this module is the loop itself, kept apart so each step has a name of its own.
"""

from __future__ import annotations

import collections
import concurrent.futures
import dataclasses
import resource
import time
from typing import TYPE_CHECKING, Any

import numpy as np
import zenoh

from vlc_client import reward_client
from vlc_client.actor.sac import SAC, ReplayBuffer
from vlc_client.bus import DEFAULT_ENDPOINT, open_session
from vlc_client.phase_clock import PhaseClock
from vlc_client.proto import ErrorCode
from vlc_client.reward_client import CriticError, RewardClient

if TYPE_CHECKING:  # the cli builds these
    from vlc_client.actor.metrics_log import MetricsLog
    from vlc_client.actor.options import Args
    from vlc_client.actor.task_env import TaskEnv

# What losing the critic looks like from here: nobody alive, or nobody answering in time.
LOST = (*reward_client.LOST, concurrent.futures.TimeoutError)  # and a pipelined reward's future timing out


class MovedEpisode(Exception):
    """The replica of this episode is gone and another serves the actor now (UNKNOWN_EPISODE)."""


def lost_or_moved(err: CriticError) -> Exception:
    """A CriticError that means the episode moved to another replica, or the error itself."""
    return MovedEpisode(str(err)) if err.code == ErrorCode.ERROR_CODE_UNKNOWN_EPISODE else err


def evaluate(agent: SAC, env: TaskEnv, episodes: int) -> float:
    """Success rate of the deterministic policy on scenes 0..episodes-1 (success at any step)."""
    from vlc_client.sim.rollout import play

    wins = 0
    for number in range(episodes):
        env.set_scene(number)
        obs, _ = env.env.reset()
        episode = play(env.env, obs, lambda obs, t: agent.act(obs, deterministic=True), env.env.max_path_length,
                       stop_on_end=True)  # fmt: skip
        wins += bool(episode.success.any())
    return wins / max(1, episodes)


def make_learner(args: Args, train: TaskEnv) -> tuple[SAC, ReplayBuffer]:
    """The SAC agent and its replay buffer, sized to the task's spaces."""
    space = train.env.action_space
    space.seed(args.seed)
    obs_dim, act_dim = train.env.observation_space.shape[0], space.shape[0]
    agent = SAC(obs_dim, act_dim, space.low, space.high, args.sac, args.seed, device=args.device)
    return agent, ReplayBuffer(obs_dim, act_dim, min(args.buffer_size, args.total_steps), args.seed)


@dataclasses.dataclass
class CriticLink:
    """What --reward vlc holds open: the bus session, the reward client, the camera rendering
    as the serving model was trained (its render spec from the server's status), and the task's
    env wrapped to take its rewards from the critic."""

    session: zenoh.Session
    client: RewardClient
    camera: Any
    env: Any  # a VLCRewardEnv
    relabels: Any = None  # a RelabelInbox (--relabel): the closed loop's new scores of stored episodes

    @classmethod
    def open(cls, args: Args, train: TaskEnv, actor_id: str) -> CriticLink:
        from vlc_client.camera_thread import CameraThread
        from vlc_client.render_spec import RenderSpec
        from vlc_client.reward_env import VLCRewardEnv, metaworld_camera
        from vlc_client.tasks import caption_of

        session = open_session(args.bus.or_default(connect=(DEFAULT_ENDPOINT,)))
        client = RewardClient(
            session, actor_id, args.namespace, timeout=args.reward_timeout_s, wait_for_server=args.server_wait_s
        )
        spec = RenderSpec.served_in(client.status()) or RenderSpec()
        if args.camera_thread:
            camera = CameraThread(lambda: metaworld_camera(train.env, spec))
        else:
            camera = metaworld_camera(train.env, spec)
        env = VLCRewardEnv(
            train.env, client, caption_of(args.task), render=camera,
            w_vlc=args.w_vlc, w_sparse=args.w_sparse, normalize=args.normalize, gamma=args.sac.gamma,
            after_success=args.vlc_after_success, on_server_loss="raise",  # the actor's own --on-server-loss decides
        )  # fmt: skip
        relabels = None
        if args.relabel:
            from vlc_client.relabel import RelabelInbox

            relabels = RelabelInbox(session, args.namespace, actor_id)
        return cls(session, client, camera, env, relabels)

    def close(self) -> None:
        if self.relabels is not None:
            self.relabels.close()
        self.env.finish_frames()
        self.client.close()
        self.camera.close()
        self.session.close()


class TrainingLoop:
    """The run's steps and the state they share: the rewards still in flight (--pipeline), and
    whether the critic is lost and the run goes on with sparse reward meanwhile."""

    def __init__(self, args: Args, train: TaskEnv, agent: SAC, buffer: ReplayBuffer, critic: CriticLink | None):
        self.args, self.train, self.agent, self.buffer, self.critic = args, train, agent, buffer, critic
        self.env = critic.env if critic is not None else train.env
        self.rng = np.random.default_rng(args.seed)
        self.in_flight: collections.deque = collections.deque()  # (slot, PendingReward), oldest first
        self.degraded = False  # --on-server-loss sparse, while no server is up
        self.critic_steps = 0
        self.slots = None  # where each critic-rewarded episode is stored, for the loop's relabels
        if critic is not None and critic.relabels is not None:
            from vlc_client.actor.relabelling import EpisodeSlots

            self.slots = EpisodeSlots(buffer)
        self.summary = {"task": args.task, "reward": args.reward, "steps": 0, "episodes": 0, "evals": []}
        self.summary["critic_losses"], self.summary["sparse_fallback_steps"], self.summary["episodes_moved"] = 0, 0, 0
        self.start_step = self.last_checkpoint = 0  # the checkpoint's step, when resumed
        self.clock = PhaseClock()  # the loop's parts, which add up to its wall time
        self.inner = PhaseClock()  # parts of the loop's "step": waiting for rewards
        self.started = time.perf_counter()
        self.cpu_started = time.process_time()

    def run(self, evaluation: TaskEnv, metrics: MetricsLog) -> None:
        """--total-steps steps (those after the checkpoint when resumed): act, learn, log each episode,
        evaluate every --eval-every and at the end, checkpoint every --checkpoint-every between episodes."""
        args, summary = self.args, self.summary
        space = self.train.env.action_space
        obs = self.new_episode()
        episode_return, episode_success = 0.0, False
        clock = self.clock
        for step in range(self.start_step + 1, args.total_steps + 1):
            with clock("act"):
                action = space.sample() if step <= args.learning_starts else self.agent.act(obs)
            try:
                try:
                    with clock("step"):
                        next_obs, reward, terminated, truncated, info = self.step(obs, action)
                except CriticError as err:
                    raise lost_or_moved(err) from err
            except (*LOST, MovedEpisode) as err:
                self.lose(err)
                obs, episode_return, episode_success = self.new_episode(), 0.0, False
                continue
            summary["steps"] = step  # counted now: a stop during the update or eval below still saves it
            obs = next_obs
            episode_return += reward
            episode_success |= bool(info.get("success", False))
            if step > args.learning_starts and self.agent.due(step):
                with clock("update"):
                    self.agent.update(self.buffer.sample(args.sac.batch_size))
            ended = terminated or truncated
            if ended:
                summary["episodes"] += 1
                record = {"step": step, "return": round(episode_return, 3), "success": episode_success}
                metrics.write(record)
            if (args.eval_every and step % args.eval_every == 0) or step == args.total_steps:
                with clock("eval"):
                    self.log_evaluation(step, evaluation, metrics)
            if ended and step < args.total_steps:  # between episodes: nothing is in flight
                if self.checkpoint_due(step):
                    with clock("checkpoint"):
                        self.save_checkpoint(step)
                with clock("new_episode"):
                    obs, episode_return, episode_success = self.new_episode(), 0.0, False

    def checkpoint_due(self, step: int) -> bool:
        every = self.args.checkpoint_every
        return bool(every) and step // every > self.last_checkpoint // every

    def save_checkpoint(self, step: int) -> None:
        """The whole training state after `step` (an episode's end) to OUT/checkpoint.safetensors."""
        import torch

        from vlc_client.actor.checkpoint import Checkpoint, generator_state, settings_of

        tensors, sac = self.agent.checkpoint()
        rows, buffer = self.buffer.checkpoint()
        state = {
            "sac": sac, "buffer": buffer, "rng": generator_state(self.rng),
            "action_space_rng": generator_state(self.train.env.action_space.np_random),
            "summary": self.summary, "critic_steps": self.critic_steps, "degraded": self.degraded,
        }  # fmt: skip
        if self.critic is not None and self.critic.env.scaler is not None:
            state["scaler"] = self.critic.env.scaler.state()
        Checkpoint(step, settings_of(self.args), state, {**tensors, **rows, "torch_rng": torch.get_rng_state()}).write(
            self.args.run_dir
        )
        self.last_checkpoint = step

    def restore(self, saved: Any) -> None:
        """Go on from a Checkpoint (`actor.checkpoint`): the next step is the one after its step."""
        import torch

        from vlc_client.actor.checkpoint import restore_generator

        state = saved.state
        self.agent.restore(saved.tensors, state["sac"])
        self.buffer.restore(saved.tensors, state["buffer"])
        restore_generator(self.rng, state["rng"])
        restore_generator(self.train.env.action_space.np_random, state["action_space_rng"])
        torch.set_rng_state(saved.tensors["torch_rng"])
        if "scaler" in state and self.critic is not None and self.critic.env.scaler is not None:
            self.critic.env.scaler.restore(state["scaler"])
        self.summary = state["summary"]
        self.summary["resumed_at"] = [*self.summary.get("resumed_at", []), saved.step]
        self.critic_steps, self.degraded = state["critic_steps"], state["degraded"]
        self.start_step = self.last_checkpoint = saved.step

    def step(self, obs: np.ndarray, action: np.ndarray) -> tuple:
        """One env step and its transition in the buffer: (next_obs, reward, terminated, truncated,
        info), the reward being what arrived now (pipelined: earlier steps' rewards, in step order)."""
        args = self.args
        if args.reward == "vlc" and not self.degraded and args.pipeline:
            next_obs, pending, terminated, truncated, info = self.env.step_pipelined(action)
            self.critic_steps += 1
            slot = self.buffer.add(obs, action, 0.0, next_obs, terminated, ready=False)
            self.in_flight.append((slot, pending))
            self.remember(slot, pending.success)
            reward = self.settle(args.pipeline)
        elif args.reward == "vlc" and not self.degraded:
            next_obs, reward, terminated, truncated, info = self.env.step(action)  # the wrapper's sum
            self.critic_steps += 1
            self.remember(self.buffer.add(obs, action, reward, next_obs, terminated), bool(info.get("success", False)))
        else:
            next_obs, env_reward, terminated, truncated, info = self.train.env.step(action)
            success = bool(info.get("success", False))
            reward = float(env_reward) if args.reward == "dense" else args.w_sparse * float(success)
            self.summary["sparse_fallback_steps"] += self.degraded
            self.buffer.add(obs, action, reward, next_obs, terminated)
        if terminated or truncated:
            reward += self.settle(0)  # the episode's rewards are all in before the next starts
        return next_obs, reward, terminated, truncated, info

    def remember(self, slot: int, success: bool) -> None:
        """Step env.t of the critic's current episode is at `slot` (for a later relabel)."""
        if self.slots is not None:
            self.slots.add(self.env.episode_id, slot, success)

    def apply_relabels(self) -> None:
        """Rewrite the stored rewards the closed loop has sent new scores for (between episodes)."""
        if self.slots is None:
            return
        for batch in self.critic.relabels.drain():
            rewritten = self.slots.apply(batch, self.env.rewards_for)
            print(f"vlc-actor: relabelled {rewritten} stored transitions of {len(batch.episodes)} episodes "
                  f"with {batch.model_version}", flush=True)  # fmt: skip
        self.summary["relabel"] = {**self.slots.counts, "dropped": self.critic.relabels.dropped,
                                   "refused": self.critic.relabels.refused}  # fmt: skip

    def settle(self, keep: int) -> float:
        """Fill in arrived rewards, in step order, waiting for the oldest while more than `keep`
        are out; returns their sum."""
        total = 0.0
        with self.inner("reward_wait"):
            while self.in_flight and (len(self.in_flight) > keep or self.in_flight[0][1].done()):
                slot, pending = self.in_flight.popleft()
                reward = self.env.resolve(pending)[0]
                self.buffer.fill(slot, reward)
                total += reward
        return total

    def lose(self, err: Exception) -> None:
        """The critic is gone: drop the rewardless transitions (never trained on), then as asked.
        With other replicas still up the episode has only moved: a new one starts at once."""
        self.in_flight.clear()
        if self.critic is not None and self.critic.client.servers():
            self.summary["episodes_moved"] += 1
            print(f"vlc-actor: episode moved to another replica ({err}); starting a new one", flush=True)
            return
        self.summary["critic_losses"] += 1
        if self.args.on_server_loss == "exit":
            raise err
        if self.args.on_server_loss == "sparse":
            if not self.degraded:
                print(f"vlc-actor: lost the critic ({err}); continuing on sparse reward", flush=True)
            self.degraded = True
            return
        print(f"vlc-actor: lost the critic ({err}); waiting for a server", flush=True)
        # The check reads the liveliness tokens this client already follows (no bus traffic), so
        # a short poll costs nothing and the actor steps again within a moment of a restart.
        started = last_note = time.monotonic()
        while not self.critic.client.servers():
            time.sleep(0.1)
            if time.monotonic() - last_note > 60:
                last_note = time.monotonic()
                print(f"vlc-actor: still waiting for a server ({last_note - started:.0f} s)", flush=True)
        print(f"vlc-actor: a server is back after {time.monotonic() - started:.1f} s; starting a new episode",
              flush=True)  # fmt: skip

    def new_episode(self) -> np.ndarray:
        """The first observation of an episode on a scene drawn at random; through the critic in
        vlc mode (its step 0), unless it is lost and still gone."""
        while True:
            if self.critic is not None:
                self.critic.env.finish_frames()  # the camera's thread has read the simulator: it may move
                self.apply_relabels()
            self.train.set_scene(int(self.rng.integers(50)))
            if self.args.reward != "vlc" or (self.degraded and not self.critic.client.servers()):
                return self.train.env.reset()[0]
            try:
                obs = self.env.reset()[0]
            except LOST as err:
                self.lose(err)
                continue
            if self.degraded:
                print("vlc-actor: the critic is back; VLC rewards again from this episode", flush=True)
                self.degraded = False
            return obs

    def profile(self) -> dict[str, Any]:
        """Where the run's time went: wall milliseconds per env step in each part of the loop
        (they add up to the wall time, `other` being the rest), the wrapper's parts of a
        critic step, the camera thread's render time, the server's time per answer, and the
        process's CPU time. `vlc-bench rl` collects it from policy.json."""
        steps = max(1, self.summary["steps"] - self.start_step)  # this process's (a resumed run's own)
        wall = time.perf_counter() - self.started
        per_step = {name: 1e3 * s / steps for name, s in sorted(self.clock.seconds.items())}
        per_step["other"] = 1e3 * wall / steps - sum(per_step.values())
        out: dict[str, Any] = {"steps": self.summary["steps"], "wall_s": wall, "steps_per_s": steps / wall}
        out["ms_per_step"] = per_step
        usage = resource.getrusage(resource.RUSAGE_SELF)
        out["cpu_ms_per_step"] = 1e3 * (time.process_time() - self.cpu_started) / steps
        out["max_rss_mib"] = usage.ru_maxrss / 1024
        if self.critic is not None:
            inside = {**self.critic.env.clock.seconds, **self.inner.seconds}
            out["critic_step_ms_per_step"] = {name: 1e3 * s / steps for name, s in sorted(inside.items())}
            camera = self.critic.env.camera_thread
            if camera is not None:
                out["camera_thread"] = {
                    "frames": camera.frames,
                    "render_ms": 1e3 * camera.render_s / max(1, camera.frames),
                }
            env = self.critic.env
            if env.answers:
                out["server_ms_per_answer"] = 1e3 * env.answer_seconds["server"] / env.answers
                out["round_trip_ms_per_answer"] = 1e3 * env.answer_seconds["round_trip"] / env.answers
        return {k: _rounded(v) for k, v in out.items()}

    def log_evaluation(self, step: int, evaluation: TaskEnv, metrics: MetricsLog) -> None:
        """The deterministic policy's success rate now: to the summary, the metrics and the terminal."""
        rate = evaluate(self.agent, evaluation, self.args.eval_episodes)
        self.summary["evals"].append({"step": step, "success_rate": rate})
        metrics.write({"step": step, "eval_success_rate": rate})
        print(
            f"vlc-actor: step {step}: eval success {rate:.0%} ({time.perf_counter() - self.started:.0f} s)", flush=True
        )


def _rounded(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    return round(value, 3) if isinstance(value, float) else value
