"""make demo: the whole product for a few minutes on this machine.

Starts vlc-server with the shipped model (rewards to runs/demo.rrd) and two SAC actors on two
Meta-World tasks, all separate processes talking only over a Zenoh bus on loopback; then
prints what happened and how to look at it. Ctrl-C or SIGTERM stops everything (policies are saved).
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import shutil
import subprocess
import sys
import time

from vlc_client import entrypoint
from vlc_client.actor.options import Args as ActorArgs
from vlc_client.actor.sac_config import SACConfig
from vlc_client.bus import BusConfig, free_loopback_endpoint, open_session
from vlc_client.proto import Status
from vlc_client.server_process import ServerNotUp, query_status, start_server, wait_for_server
from vlc_client.signals import stop_processes
from vlc_service.checkpoint_files import default_checkpoint
from vlc_service.server.cli import private_server_flags

BIN = pathlib.Path(sys.executable).parent


@dataclasses.dataclass(frozen=True)
class Args:
    tasks: str = "reach-v3,button-press-topdown-v3"
    """Comma-separated Meta-World tasks, one actor each."""
    steps: int = 1500
    """Environment steps per actor."""
    out: pathlib.Path = pathlib.Path("runs")
    """Where demo.rrd and the actors' runs go."""


def wait_until_up(session, namespace: str, server: subprocess.Popen) -> None:
    """The harness's wait, its failure told in the demo's words (the server's output is on this terminal)."""
    try:
        wait_for_server(session, namespace, server, server_id="demo", timeout=120)
    except ServerNotUp:
        if server.poll() is not None:
            raise SystemExit("demo: vlc-server exited before it came up; see its output above") from None
        raise SystemExit("demo: vlc-server did not come up") from None


def server_flags(endpoint: str, namespace: str, rrd: pathlib.Path) -> list[str]:
    """vlc-server with the shipped model on the demo's own endpoint, its rewards recorded to `rrd`."""
    return private_server_flags(default_checkpoint(), endpoint, namespace, server_id="demo", rerun=f"save:{rrd}")


def actor_command(args: Args, i: int, task: str, endpoint: str, namespace: str) -> list:
    """vlc-actor on `task`, VLC + sparse reward from the demo's server, small enough for minutes
    (built from vlc-actor's own options: a flag for each field not at its default)."""
    actor = ActorArgs(task=task, reward="vlc", bus=BusConfig(connect=(endpoint,)), namespace=namespace,
                      actor_id=f"demo-{i}-{task}", total_steps=args.steps, learning_starts=args.steps // 3,
                      max_episode_steps=150, eval_every=args.steps // 2, eval_episodes=3, pipeline=4,
                      sac=SACConfig(batch_size=128), out=args.out / f"demo-{task}",
                      rerun=f"save:{args.out / f'demo-{task}.rrd'}")  # fmt: skip
    return [BIN / "vlc-actor", *entrypoint.flags_of(actor)]


def report(args: Args, tasks: list[str], codes: list[int], final: Status | None, wall_s: float) -> None:
    """What the server and each actor did, and how to look at the recordings."""
    rrd = args.out / "demo.rrd"
    print(f"\ndemo: done in {wall_s:.0f} s")
    if final is not None:
        print(f"  vlc-server {final.model_version}: {final.observations} observations, {final.rewards} rewards, "
              f"{final.errors} errors; latency p50 {final.latency_p50_ms:.1f} ms, p99 {final.latency_p99_ms:.1f} ms, "
              f"mean batch {final.mean_batch_size:.2f}")  # fmt: skip
    for task, code in zip(tasks, codes, strict=True):
        lines = [json.loads(x) for x in (args.out / f"demo-{task}" / "metrics.jsonl").read_text().splitlines()]
        episodes = [x for x in lines if "return" in x]
        evals = [x for x in lines if "eval_success_rate" in x]
        last = f"{evals[-1]['eval_success_rate']:.0%}" if evals else "n/a"
        print(f"  {task}: exit {code}, {len(episodes)} episodes, {sum(e['success'] for e in episodes)} successful; "
              f"eval success rate at the end {last} (a few minutes of SAC: expect little)")  # fmt: skip
    actor_rrds = " ".join(str(args.out / f"demo-{task}.rrd") for task in tasks)
    print(f"\nLook at the reward curves (server) and the actors' returns and success rates, one recording:\n"
          f"  {BIN / 'rerun'} {rrd} {actor_rrds}\n(or run vlc-server --rerun serve and open its URL)")  # fmt: skip


def main(args: Args) -> None:
    tasks = args.tasks.split(",")
    args.out.mkdir(parents=True, exist_ok=True)
    rrd = args.out / "demo.rrd"
    for task in tasks:  # a fresh run each time: metrics.jsonl is appended to
        shutil.rmtree(args.out / f"demo-{task}", ignore_errors=True)
    endpoint, namespace = free_loopback_endpoint(), "demo"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    children: list[subprocess.Popen] = []
    session = None
    started = time.monotonic()
    try:
        print(f"demo: starting vlc-server on {endpoint} (rewards to {rrd})", flush=True)
        server = start_server(server_flags(endpoint, namespace, rrd), env=env)
        children.append(server)
        session = open_session(BusConfig(connect=(endpoint,)))
        wait_until_up(session, namespace, server)
        for i, task in enumerate(tasks):
            print(f"demo: starting vlc-actor on {task} ({args.steps} steps, VLC + sparse reward)", flush=True)
            children.append(subprocess.Popen(actor_command(args, i, task, endpoint, namespace), env=env))
        codes = [actor.wait() for actor in children[1:]]
        final = query_status(session, namespace)
    except KeyboardInterrupt:
        print("\ndemo: interrupted; stopping every process", flush=True)
        codes, final = None, None
    finally:
        if session is not None:
            session.close()
        stop_processes(reversed(children), timeout=20)  # the actors first
    if codes is None:
        raise SystemExit(130)
    report(args, tasks, codes, final, time.monotonic() - started)
    if any(codes):
        raise SystemExit(1)


if __name__ == "__main__":
    # stop_on_sigterm: a second Ctrl-C, or a stop from outside, cannot cut the clean-up short
    entrypoint.run("demo", Args, main, __doc__, stop_on_sigterm=True)
