"""vlc-actor: SAC on one Meta-World task, rewarded by vlc-server over the bus (or not, to compare).

    vlc-actor --task drawer-open-v3 --reward vlc      # VLC + 50 x sparse success (the paper's)
    vlc-actor --task drawer-open-v3 --reward sparse   # 50 x success only
    vlc-actor --task drawer-open-v3 --reward dense    # Meta-World's hand-designed reward (reference)

Every --eval-every steps the deterministic policy runs --eval-episodes episodes on fixed
scenes; the success rate (success at any step, Meta-World's convention) goes to
OUT/metrics.jsonl with training episodes' returns. With --reward vlc the camera is rendered
exactly as the serving model was trained (its render spec comes from the server's status).
"""

from __future__ import annotations

import collections
import concurrent.futures
import dataclasses
import json
import os
import pathlib
import socket
import sys
import time
from typing import Annotated, Literal

import numpy as np
import torch
import tyro

from vlc_client.actor.sac import SAC, ReplayBuffer, SACConfig
from vlc_client.bus import DEFAULT_ENDPOINT, BusConfig, open_session
from vlc_client.rerun_sink import RerunTarget, open_recording
from vlc_client.reward_client import CriticError, NoServerError, RewardClient, RewardTimeout
from vlc_client.signals import stop_once_on_sigterm_or_ctrl_c

# What losing the critic looks like from here: nobody alive, or nobody answering in time.
LOST = (NoServerError, RewardTimeout, concurrent.futures.TimeoutError)


@dataclasses.dataclass(frozen=True)
class Args:
    task: str = "reach-v3"
    """Meta-World v3 task."""
    reward: Literal["vlc", "sparse", "dense"] = "vlc"
    """vlc: critic reward + w_sparse x success; sparse: w_sparse x success; dense: Meta-World's own reward."""
    total_steps: int = 100_000
    """Environment steps to train for."""
    learning_starts: int = 4000
    """Random actions before the first update (as the official code)."""
    buffer_size: int = 1_000_000
    """Replay buffer transitions."""
    max_episode_steps: int = 500
    """Episode length (the paper's 500)."""
    eval_every: int = 10_000
    """Evaluate every this many steps (0: only at the end)."""
    eval_episodes: int = 10
    """Episodes per evaluation (fixed scenes)."""
    w_vlc: float = 1.0
    """Weight of the scaled critic reward."""
    w_sparse: float = 50.0
    """Weight of the sparse success reward (vlc and sparse modes)."""
    normalize: bool = True
    """Scale the critic reward as Gymnasium's NormalizeReward does."""
    pipeline: int = 0
    """vlc mode: steps that may await their reward while the actor goes on (0: wait for each)."""
    on_server_loss: Literal["exit", "wait", "sparse"] = "exit"
    """When the critic goes away: exit with an error, wait for a server (back-off), or go on with sparse reward."""
    seed: int = 0
    """Seed of the policy, the replay sampling and the scene order."""
    out: pathlib.Path | None = None
    """Run directory (metrics.jsonl, policy.safetensors); default runs/actor-<task>-<reward>-<seed>."""
    namespace: str = "default"
    """Bus namespace of the server."""
    actor_id: str = ""
    """This actor's name on the bus; default <task>-<seed>-<host>-<pid>."""
    bus: Annotated[BusConfig, tyro.conf.OmitArgPrefixes] = BusConfig()
    """Where to join the bus (no --listen, --connect or --zenoh-config: connect to tcp/127.0.0.1:7447)."""
    server_wait_s: float = 30.0
    """How long to wait for a vlc-server to appear (vlc mode)."""
    reward_timeout_s: float = 10.0
    """How long one reward may take before the run stops with an error."""
    threads: int = 1
    """Torch CPU threads for the policy."""
    device: str = "cpu"
    """Torch device of the policy and its updates: cpu, cuda, cuda:1, ..."""
    rerun: str = "off"
    """Metrics to Rerun (episode return and success, eval success rate over env steps): off, save:PATH.rrd, connect:URL; the recording is the server's (vlc-<namespace>)."""
    sac: SACConfig = SACConfig()
    """SAC hyper-parameters."""

    def __post_init__(self) -> None:
        from vlc_client.sim import caption_of

        RerunTarget.parse(self.rerun)
        if self.pipeline and self.reward != "vlc":
            raise ValueError("--pipeline applies to --reward vlc only")
        if not 0 <= self.pipeline < self.learning_starts:
            raise ValueError(f"--pipeline must be in 0..--learning-starts - 1, got {self.pipeline}")
        caption_of(self.task)  # ValueError naming the task when unknown
        if self.total_steps < 1 or self.max_episode_steps < 1 or self.eval_episodes < 0:
            raise ValueError("--total-steps, --max-episode-steps must be >= 1 and --eval-episodes >= 0")

    @property
    def run_dir(self) -> pathlib.Path:
        return self.out or pathlib.Path("runs") / f"actor-{self.task}-{self.reward}-{self.seed}"


class TaskEnv:
    """One Meta-World task; each reset draws one of its 50 scenes."""

    def __init__(self, task: str, seed: int, max_steps: int) -> None:
        from vlc_client.sim.env import Scene, SceneBank, make_env

        self._scene, self._bank = Scene, SceneBank()
        self.task, self.seed = task, seed
        self.env = make_env(task)
        self.env.max_path_length = max_steps

    def set_scene(self, number: int) -> None:
        self.env.set_task(self._bank.task(self._scene.numbered(self.task, self.seed, number)))


class MetricsLog:
    """Episode and evaluation metrics to OUT/metrics.jsonl and, when asked, to Rerun."""

    def __init__(self, path: pathlib.Path, rerun: str, namespace: str, actor_id: str) -> None:
        self.file = path.open("a", buffering=1)  # line-buffered: follow it with tail -f
        self.rerun, self.prefix = None, f"vlc/{namespace}/actor/{actor_id}"
        target = RerunTarget.parse(rerun)
        if target.kind != "off":
            import rerun as rr

            self.rr = rr
            self.rerun, where = open_recording(target, namespace)
            print(f"vlc-actor: metrics to Rerun: {where}", flush=True)

    def write(self, record: dict) -> None:
        self.file.write(json.dumps(record) + "\n")
        if self.rerun is None:
            return
        self.rerun.set_time("env_step", sequence=record["step"])
        self.rerun.set_time("step", sequence=record["step"])  # so the server's view shows it on its timeline
        for name in ("return", "success", "eval_success_rate"):
            if name in record:
                self.rerun.log(f"{self.prefix}/{name}", self.rr.Scalars(float(record[name])))

    def close(self) -> None:
        self.file.close()
        if self.rerun is not None:
            self.rerun.flush(timeout_sec=5.0)
            self.rerun.disconnect()


def evaluate(agent: SAC, env: TaskEnv, episodes: int) -> float:
    """Success rate of the deterministic policy on scenes 0..episodes-1 (success at any step)."""
    wins = 0
    for number in range(episodes):
        env.set_scene(number)
        obs, _ = env.env.reset()
        done, success = False, False
        while not done:
            obs, _, terminated, truncated, info = env.env.step(agent.act(obs, deterministic=True))
            success |= bool(info.get("success", False))
            done = terminated or truncated
        wins += success
    return wins / max(1, episodes)


def main(args: Args) -> dict:
    from safetensors.torch import save_file

    from vlc_client.reward_env import VLCRewardEnv, metaworld_camera
    from vlc_client.sim import caption_of
    from vlc_client.sim.render import RenderSpec

    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(args.seed)
    out = args.run_dir
    out.mkdir(parents=True, exist_ok=True)
    train = TaskEnv(args.task, args.seed, args.max_episode_steps)
    evaluation = TaskEnv(args.task, args.seed + 10_000, args.max_episode_steps)
    space = train.env.action_space
    space.seed(args.seed)
    obs_dim, act_dim = train.env.observation_space.shape[0], space.shape[0]
    # Before the camera: Adam imports Triton, whose LLVM segfaults once Mesa's (EGL) is loaded.
    agent = SAC(obs_dim, act_dim, space.low, space.high, args.sac, args.seed, device=args.device)
    buffer = ReplayBuffer(obs_dim, act_dim, min(args.buffer_size, args.total_steps), args.seed)

    actor_id = args.actor_id or f"{args.task}-{args.seed}-{socket.gethostname()}-{os.getpid()}"
    session = client = camera = None
    env = train.env
    if args.reward == "vlc":
        session = open_session(args.bus.or_default(connect=(DEFAULT_ENDPOINT,)))
        client = RewardClient(
            session, actor_id, args.namespace, timeout=args.reward_timeout_s, wait_for_server=args.server_wait_s
        )
        render = json.loads(client.status().render_json or "{}")
        camera = metaworld_camera(train.env, RenderSpec.from_dict(render) if render else RenderSpec())
        env = VLCRewardEnv(
            train.env, client, caption_of(args.task), render=camera,
            w_vlc=args.w_vlc, w_sparse=args.w_sparse, normalize=args.normalize, gamma=args.sac.gamma,
        )  # fmt: skip
    metrics = MetricsLog(out / "metrics.jsonl", args.rerun, args.namespace, actor_id)
    summary = {"task": args.task, "reward": args.reward, "steps": 0, "episodes": 0, "evals": []}
    started = time.perf_counter()
    in_flight: collections.deque = collections.deque()  # (slot, PendingReward), oldest first
    degraded = False  # --on-server-loss sparse, while no server is up
    summary["critic_losses"], summary["sparse_fallback_steps"] = 0, 0

    def settle(keep: int) -> float:
        """Fill in arrived rewards, in step order, waiting for the oldest while more than `keep`
        are out; returns their sum."""
        total = 0.0
        while in_flight and (len(in_flight) > keep or in_flight[0][1].done()):
            slot, pending = in_flight.popleft()
            reward = env.resolve(pending)[0]
            buffer.fill(slot, reward)
            total += reward
        return total

    def lose(err: Exception) -> None:
        """The critic is gone: drop the rewardless transitions (never trained on), then as asked."""
        nonlocal degraded
        in_flight.clear()
        summary["critic_losses"] += 1
        if args.on_server_loss == "exit":
            raise err
        if args.on_server_loss == "sparse":
            if not degraded:
                print(f"vlc-actor: lost the critic ({err}); continuing on sparse reward", flush=True)
            degraded = True
            return
        print(f"vlc-actor: lost the critic ({err}); waiting for a server", flush=True)
        delay, waited = 1.0, 0.0
        while not client.servers():
            time.sleep(delay)
            waited += delay
            delay = min(2 * delay, 30.0)  # back-off
        print(f"vlc-actor: a server is back after {waited:.0f} s; starting a new episode", flush=True)

    def new_episode():
        nonlocal degraded
        while True:
            train.set_scene(int(rng.integers(50)))
            if args.reward != "vlc" or (degraded and not client.servers()):
                return train.env.reset()[0]
            try:
                obs = env.reset()[0]
            except LOST as err:
                lose(err)
                continue
            if degraded:
                print("vlc-actor: the critic is back; VLC rewards again from this episode", flush=True)
                degraded = False
            return obs

    critic_steps = 0
    try:
        obs = new_episode()
        episode_return, episode_success = 0.0, False
        for step in range(1, args.total_steps + 1):
            action = space.sample() if step <= args.learning_starts else agent.act(obs)
            try:
                if args.reward == "vlc" and not degraded and args.pipeline:
                    next_obs, pending, terminated, truncated, info = env.step_pipelined(action)
                    critic_steps += 1
                    in_flight.append((buffer.add(obs, action, 0.0, next_obs, terminated, ready=False), pending))
                    reward = settle(args.pipeline)
                elif args.reward == "vlc" and not degraded:
                    next_obs, reward, terminated, truncated, info = env.step(action)  # the wrapper's sum
                    critic_steps += 1
                    buffer.add(obs, action, reward, next_obs, terminated)
                else:
                    next_obs, env_reward, terminated, truncated, info = train.env.step(action)
                    success = bool(info.get("success", False))
                    reward = float(env_reward) if args.reward == "dense" else args.w_sparse * float(success)
                    summary["sparse_fallback_steps"] += degraded
                    buffer.add(obs, action, reward, next_obs, terminated)
                if terminated or truncated:
                    reward += settle(0)  # the episode's rewards are all in before the next starts
            except LOST as err:
                lose(err)
                obs, episode_return, episode_success = new_episode(), 0.0, False
                continue
            summary["steps"] = step  # counted now: a stop during the update or eval below still saves it
            obs = next_obs
            episode_return += reward
            episode_success |= bool(info.get("success", False))
            if step > args.learning_starts and agent.due(step):
                agent.update(buffer.sample(args.sac.batch_size))
            if terminated or truncated:
                summary["episodes"] += 1
                record = {"step": step, "return": round(episode_return, 3), "success": episode_success}
                metrics.write(record)
                obs, episode_return, episode_success = new_episode(), 0.0, False
            if (args.eval_every and step % args.eval_every == 0) or step == args.total_steps:
                rate = evaluate(agent, evaluation, args.eval_episodes)
                summary["evals"].append({"step": step, "success_rate": rate})
                metrics.write({"step": step, "eval_success_rate": rate})
                print(
                    f"vlc-actor: step {step}: eval success {rate:.0%} ({time.perf_counter() - started:.0f} s)",
                    flush=True,
                )
    finally:
        metrics.close()
        save_file(agent.state_dict(), str(out / "policy.safetensors"))
        (out / "policy.json").write_text(json.dumps({**summary, "args": _jsonable(args)}, indent=2) + "\n")
        if client is not None:
            client.close()
        if camera is not None:
            camera.close()
        if session is not None:
            session.close()
    summary["critic_rewards"] = critic_steps
    summary["wall_s"] = round(time.perf_counter() - started, 1)
    lost = f"; critic lost {summary['critic_losses']}x" if summary["critic_losses"] else ""
    if summary["sparse_fallback_steps"]:
        lost += f", {summary['sparse_fallback_steps']} steps on sparse reward meanwhile"
    print(f"vlc-actor: {summary['steps']} steps, {summary['episodes']} episodes in {summary['wall_s']} s{lost}; "
          f"policy in {out}/policy.safetensors", flush=True)  # fmt: skip
    return summary


def _jsonable(args: Args) -> dict:
    return json.loads(json.dumps(dataclasses.asdict(args), default=str))


def cli() -> None:
    stop_once_on_sigterm_or_ctrl_c()  # a supervisor's stop saves the policy too
    try:
        main(tyro.cli(Args, description=__doc__))
    except (ValueError, NoServerError, RewardTimeout, CriticError) as err:
        print(f"vlc-actor: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    except KeyboardInterrupt:
        print("vlc-actor: interrupted (policy saved)", file=sys.stderr)
        raise SystemExit(130) from None


if __name__ == "__main__":
    cli()
