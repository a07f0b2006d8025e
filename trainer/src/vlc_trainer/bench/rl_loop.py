"""The closed loop of one `vlc-bench rl` vlc-loop run: a vlc-server of its own that publishes
the run's episodes, and a vlc-loop that trains on them and hands its models back, so each
seed's critic learns from that seed's policy alone (runs never share an online critic)."""

from __future__ import annotations

import json
import subprocess
import sys

from vlc_client.bus import free_loopback_endpoint
from vlc_client.server_process import start_server, wait_for_server_at
from vlc_client.signals import stop_processes
from vlc_trainer.bench.options import RLBench


def namespace_of(task: str, seed: int) -> str:
    return f"bench-rl-loop-{task}-{seed}"


def loop_command(bench: RLBench, task: str, seed: int, endpoint: str) -> list[str]:
    checkpoint = bench.critic_of(task)[0]
    tasks = json.loads((checkpoint / "config.json").read_text()).get("tasks") or ["mw50"]
    loop = bench.loop
    return [sys.executable, "-m", "vlc_trainer.loop_cli", "--checkpoint", str(checkpoint),
            "--data", *map(str, loop.data), "--tasks", ",".join(tasks),
            "--out", str(bench.out / f"{task}-vlc-loop-{seed}" / "loop"), "--namespace", namespace_of(task, seed),
            "--connect", endpoint, "--ring", str(loop.ring), "--relabel" if loop.relabel else "--no-relabel",
            "--episodes-per-round", str(loop.episodes_per_round),
            "--steps-per-round", str(loop.steps_per_round), "--lr", str(loop.lr),
            "--gate-margin", str(loop.gate_margin), "--seed", str(seed), "--threads", "1", "--no-progress"]  # fmt: skip


def start_loop(bench: RLBench, task: str, seed: int, log) -> tuple[str, list[subprocess.Popen]]:
    """(the endpoint the run's actor connects to, [its server, its vlc-loop]), both up."""
    endpoint, namespace = free_loopback_endpoint(), namespace_of(task, seed)
    server = start_server(
        ["--checkpoint", str(bench.critic_of(task)[0]), "--listen", endpoint, "--namespace", namespace,
         "--threads", "1", "--device", bench.device, "--publish-episodes", "--log-level", "warning"],
        stdout=log, stderr=log,
    )  # fmt: skip
    processes = [server]
    try:
        wait_for_server_at(endpoint, namespace, server, timeout=300)
        processes.append(
            subprocess.Popen(loop_command(bench, task, seed, endpoint), stdout=log, stderr=subprocess.STDOUT)
        )
    except BaseException:
        stop_processes(processes)
        raise
    return endpoint, processes
