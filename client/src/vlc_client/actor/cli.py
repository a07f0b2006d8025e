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

import dataclasses
import json
import os
import pathlib
import socket
import time
from typing import Annotated, Literal

import tyro

from vlc_client import entrypoint
from vlc_client.actor.sac_config import SACConfig
from vlc_client.bus import BusConfig
from vlc_client.rerun_target import RerunTarget, open_recording

# torch, the simulator and the bus's client load in main(), after the arguments are parsed:
# --help and a bad argument answer in well under a second.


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
    pipeline: int = 4
    """vlc mode: steps that may await their reward while the actor goes on (0: wait for each; other rewards have none)."""
    camera_thread: bool = True
    """vlc mode: render each frame on a thread of its own, so that with --pipeline > 0 it overlaps the SAC update."""
    relabel: bool = True
    """vlc mode: take the closed loop's relabels (vlc-loop --relabel): when it publishes a new critic, the critic part of the stored rewards of this run's episodes is rewritten with the new critic's scores."""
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
        from vlc_client.tasks import caption_of

        RerunTarget.parse(self.rerun)
        if self.reward == "vlc" and not 0 <= self.pipeline < self.learning_starts:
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
        from vlc_client.sim.env import Scene, SceneBank, bare_env

        self._scene, self._bank = Scene, SceneBank()
        self.task, self.seed = task, seed
        self.env = bare_env(task)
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
            self._opened = open_recording(target, namespace)
            self.rerun = self._opened.stream
            print(f"vlc-actor: metrics to Rerun: {self._opened.where}", flush=True)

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
            self._opened.close()


def main(args: Args) -> dict:
    import torch
    from safetensors.torch import save_file

    from vlc_client.actor.training import CriticLink, TrainingLoop, make_learner

    torch.set_num_threads(args.threads)
    warn_of_emulated_bf16(args)
    out = args.run_dir
    out.mkdir(parents=True, exist_ok=True)
    train = TaskEnv(args.task, args.seed, args.max_episode_steps)
    evaluation = TaskEnv(args.task, args.seed + 10_000, args.max_episode_steps)
    # Before the camera: Adam imports Triton, whose LLVM segfaults once Mesa's (EGL) is loaded.
    agent, buffer = make_learner(args, train)
    actor_id = args.actor_id or f"{args.task}-{args.seed}-{socket.gethostname()}-{os.getpid()}"
    critic = CriticLink.open(args, train, actor_id) if args.reward == "vlc" else None
    metrics = MetricsLog(out / "metrics.jsonl", args.rerun, args.namespace, actor_id)
    loop = TrainingLoop(args, train, agent, buffer, critic)
    summary = loop.summary
    try:
        loop.run(evaluation, metrics)
    finally:
        summary["profile"] = loop.profile()
        metrics.close()
        save_file(agent.state_dict(), str(out / "policy.safetensors"))
        (out / "policy.json").write_text(json.dumps({**summary, "args": _jsonable(args)}, indent=2) + "\n")
        if critic is not None:
            critic.close()
    summary["critic_rewards"] = loop.critic_steps
    summary["wall_s"] = round(time.perf_counter() - loop.started, 1)
    lost = f"; critic lost {summary['critic_losses']}x" if summary["critic_losses"] else ""
    if summary["sparse_fallback_steps"]:
        lost += f", {summary['sparse_fallback_steps']} steps on sparse reward meanwhile"
    print(f"vlc-actor: {summary['steps']} steps, {summary['episodes']} episodes in {summary['wall_s']} s{lost}; "
          f"policy in {out}/policy.safetensors", flush=True)  # fmt: skip
    return summary


def warn_of_emulated_bf16(args: Args) -> None:
    from vlc_client.actor.sac_config import cpu_has_bf16_units

    if args.sac.bf16 and args.device == "cpu" and cpu_has_bf16_units() is False:
        print("vlc-actor: warning: --sac.bf16 on a CPU without bf16 units (no amx_bf16 or avx512_bf16 in "
              "/proc/cpuinfo): the update is emulated, many times slower than float32 (13x on an AMD EPYC; "
              "vlc-bench sac measures it here)", flush=True)  # fmt: skip


def _jsonable(args: Args) -> dict:
    return json.loads(json.dumps(dataclasses.asdict(args), default=str))


def cli() -> None:
    from vlc_client.reward_client import CriticError, NoServerError, RewardTimeout

    entrypoint.run(
        "vlc-actor", Args, main, __doc__, expected=(ValueError, NoServerError, RewardTimeout, CriticError),
        interrupted="interrupted (policy saved)", stop_on_sigterm=True,  # a supervisor's stop saves the policy too
    )  # fmt: skip


if __name__ == "__main__":
    cli()
