"""vlc-server: the Video-Language Critic as a long-running reward service on the Zenoh bus.

Actors publish Observations (caption + frame) on vlc/<ns>/obs/<actor_id>; every one is
answered with a Reward on vlc/<ns>/reward/<actor_id> (reward = score_t - score_0) or an
Error on vlc/<ns>/error/<actor_id>. Out of the box: the shipped models/vlc-mw50, the CPU,
a Zenoh peer listening on tcp/127.0.0.1:7447 (no router needed), namespace "default".

    vlc-server                                        # defaults
    vlc-server --checkpoint runs/train/best --device cuda --graph compile --bf16 --rerun serve
    vlc-server --mode client --connect tcp/router-host:7447           # through a router
    vlc-server --mode client --connect tcp/127.0.0.1:7447 --shard auto  # one of several replicas (shard.py)
"""

from __future__ import annotations

import dataclasses
import logging
import pathlib
import signal
import sys
import threading
from typing import TYPE_CHECKING, Annotated, Literal

import tyro

from vlc_client.bus import DEFAULT_ENDPOINT, BusConfig, open_session
from vlc_client.keys import DEFAULT_NAMESPACE
from vlc_client.rerun_target import RerunTarget
from vlc_service import checkpoint_files as checkpoint
from vlc_service import entrypoint
from vlc_service.live_view import RerunLimits
from vlc_service.server.shard import Shard
from vlc_service.settings import Batching, Inference, Limits, WireLimits

if TYPE_CHECKING:
    from vlc_service.server.app import CriticServer

# torch, the model and the server load in build() and main(), after the arguments are parsed:
# --help and a bad argument answer in well under a second.


@dataclasses.dataclass(frozen=True)
class Args:
    checkpoint: pathlib.Path = checkpoint.default_checkpoint()
    """Checkpoint directory (config.json + model.safetensors); default: the shipped models/vlc-mw50."""
    device: str = "cpu"
    """Torch device: cpu, cuda, cuda:1, ..."""
    clip_path: str = ""
    """A clip checkpoint's CLIP directory on this machine, if not where its config.json says (its weights' sha256 must be the recorded one); announced clip checkpoints are loaded with it too."""
    inference: Annotated[Inference, tyro.conf.OmitArgPrefixes] = Inference()
    """How the critic runs: the tower as a graph, bf16."""
    namespace: str = DEFAULT_NAMESPACE
    """Bus namespace: keys live under vlc/<namespace>/."""
    server_id: str = ""
    """This server's name on the bus (liveliness token, status); default: <host>-<pid>."""
    bus: Annotated[BusConfig, tyro.conf.OmitArgPrefixes] = BusConfig()
    """Where to join the bus (a peer with no --listen, --connect or --zenoh-config listens on tcp/127.0.0.1:7447)."""
    shard: str = "0/1"
    """Replicas behind a router: auto (share the actors among the live replicas; a dead one's actors move to the others) or I/N (a fixed share: crc32(actor id) mod N == I)."""
    batching: Annotated[Batching, tyro.conf.OmitArgPrefixes] = Batching()
    """Dynamic batching across streams."""
    limits: Annotated[Limits, tyro.conf.OmitArgPrefixes] = Limits()
    """Bounds on live state."""
    wire: Annotated[WireLimits, tyro.conf.OmitArgPrefixes] = WireLimits()
    """What one message may hold."""
    follow_models: bool = True
    """Hot-swap to checkpoints announced on vlc/<ns>/model/announce (and the latest one at start)."""
    publish_episodes: bool = False
    """The closed loop: publish every finished episode (its frames' frozen tower features, caption, success, scores) on vlc/<ns>/loop/episode/<actor> for vlc-loop to train on."""
    rerun: str = "off"
    """The live view in Rerun: off, serve (browser viewer; prints its URL), save:PATH.rrd, connect:URL."""
    rerun_bind: str = "127.0.0.1"
    """Address the `--rerun serve` viewer listens on: loopback by default; 0.0.0.0 (every interface) shows every caption and frame to the network, so it is an explicit choice."""
    rerun_view: RerunLimits = RerunLimits()
    """What the Rerun view may cost (decimation and limits)."""
    threads: int = 0
    """Torch CPU threads (0: torch's default)."""
    duration_s: float = 0.0
    """Stop after this many seconds (0: run until Ctrl-C or SIGTERM)."""
    log_level: Literal["debug", "info", "warning", "error"] = "info"
    """Log verbosity (stderr)."""

    def __post_init__(self) -> None:
        RerunTarget.parse(self.rerun)
        Shard.parse(self.shard)
        if self.duration_s < 0:
            raise ValueError(f"--duration-s must be >= 0, got {self.duration_s}")


def private_server_flags(checkpoint: pathlib.Path, endpoint: str, namespace: str, **fields) -> list[str]:
    """vlc-server's flags for a server of a bench's, a search's or a test's own: on `endpoint` only,
    following no announced model (it serves `checkpoint` throughout), logging warnings only (a
    piped stderr then never fills up); `fields`: any other Args field."""
    from vlc_client.entrypoint import flags_of

    private = {"follow_models": False, "log_level": "warning"}
    return flags_of(Args(**{"checkpoint": checkpoint, "bus": BusConfig(listen=(endpoint,)), "namespace": namespace,
                            **private, **fields}))  # fmt: skip


def build(args: Args, session) -> CriticServer:
    """The server for `args` on `session` (loads the checkpoint, opens Rerun); not started."""
    from vlc_service import checkpoint
    from vlc_service.live_view import RewardLog
    from vlc_service.server.app import CriticServer, default_server_id
    from vlc_service.streaming import LoadedModel

    model, config = checkpoint.load(args.checkpoint, device=args.device, clip_path=args.clip_path or None)
    target = dataclasses.replace(RerunTarget.parse(args.rerun), bind=args.rerun_bind)
    server_id = args.server_id or default_server_id()
    rerun = RewardLog(target, namespace=args.namespace, server_id=server_id, limits=args.rerun_view) if (
        target.kind != "off") else None  # fmt: skip
    if rerun is not None:
        print(f"vlc-server: rewards to Rerun: {rerun.url}", flush=True)
        if target.kind == "serve" and args.rerun_bind not in ("127.0.0.1", "localhost", "::1"):
            print(f"vlc-server: the live view listens on {args.rerun_bind} (--rerun-bind): not only this machine "
                  "can see it", flush=True)  # fmt: skip
    return CriticServer(
        session,
        LoadedModel(model, config.version, config, inference=args.inference),
        namespace=args.namespace,
        server_id=server_id,
        limits=args.limits,
        batching=args.batching,
        wire=args.wire,
        follow_models=args.follow_models,
        rerun=rerun,
        device=args.device,
        shard=Shard.parse(args.shard),
        publish_episodes=args.publish_episodes,
        clip_path=args.clip_path or None,
    )


def bus_of(args: Args) -> BusConfig:
    """The server's bus: a plain peer listens on the well-known endpoint the actors connect to."""
    return args.bus.or_default(listen=(DEFAULT_ENDPOINT,)) if args.bus.mode == "peer" else args.bus


def main(args: Args) -> None:
    checkpoint.read_config(args.checkpoint)  # a wrong --checkpoint is named before torch loads (seconds)
    import torch

    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(name)s %(levelname)s %(message)s")
    if args.threads:
        torch.set_num_threads(args.threads)
    bus = bus_of(args)
    session = open_session(bus)
    stop = threading.Event()
    try:
        server = build(args, session)
        previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
        with server:
            where = ", ".join(bus.listen + bus.connect) or "Zenoh defaults"
            print(
                f"vlc-server: serving {server.model_version} as {server.server_id} "
                f"on {where}, namespace {args.namespace!r}; Ctrl-C stops",
                flush=True,
            )
            stop.wait(args.duration_s or None)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        stats = server.stats
        print(
            f"vlc-server: stopped after {stats.uptime_s:.1f} s: {stats.observations} observations, "
            f"{stats.rewards} rewards, {stats.errors} errors, p50 {stats.latency_ms(50):.2f} ms",
            flush=True,
        )
    finally:
        session.close()


def cli() -> None:
    entrypoint.run("vlc-server", Args, main, __doc__)


if __name__ == "__main__":
    cli()
    sys.exit(0)
