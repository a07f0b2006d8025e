"""vlc-actor's options (what `--help` prints), torch-free so that `--help` and a bad argument
answer in well under a second; the cli (vlc_client.actor.cli) runs them."""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Annotated, Literal

import tyro

from vlc_client.actor.sac_config import SACConfig
from vlc_client.bus import BusConfig
from vlc_client.keys import DEFAULT_NAMESPACE
from vlc_client.rerun_target import RerunTarget
from vlc_client.reward_weights import W_SPARSE, W_VLC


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
    w_vlc: float = W_VLC
    """Weight of the scaled critic reward."""
    w_sparse: float = W_SPARSE
    """Weight of the sparse success reward (vlc and sparse modes)."""
    normalize: bool = True
    """Scale the critic reward as Gymnasium's NormalizeReward does."""
    vlc_after_success: Literal["score", "hold"] = "score"
    """vlc mode: the critic's term after an episode's first success: the critic's score of the video so far (the paper's), or held at its value at the first success (the critic's successes end there; its score of a success held on falls)."""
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
    checkpoint_every: int = 5_000
    """Write the whole training state (networks, optimisers, replay buffer, generators) to OUT/checkpoint.safetensors at the first episode end after every this many steps, for --resume (0: never); removed when the run ends."""
    resume: bool = False
    """Go on from OUT/checkpoint.safetensors, when there is one, as if the run had never stopped (its settings must match); without one, start afresh."""
    namespace: str = DEFAULT_NAMESPACE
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
        if self.total_steps < 1 or self.max_episode_steps < 1 or self.eval_episodes < 0 or self.checkpoint_every < 0:
            raise ValueError(
                "--total-steps, --max-episode-steps must be >= 1, --eval-episodes and --checkpoint-every >= 0"
            )

    @property
    def run_dir(self) -> pathlib.Path:
        return self.out or pathlib.Path("runs") / f"actor-{self.task}-{self.reward}-{self.seed}"
