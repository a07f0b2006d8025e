"""The closed loop of one `vlc-bench rl` vlc-loop run: a vlc-server of its own that publishes
the run's episodes, and a vlc-loop that trains on them and hands its models back, so each
seed's critic learns from that seed's policy alone (runs never share an online critic)."""

from __future__ import annotations

import json
import pathlib
import statistics
import subprocess
import sys

from vlc_client.bus import free_loopback_endpoint
from vlc_client.entrypoint import flags_of
from vlc_client.server_process import start_server, wait_for_server_at
from vlc_client.signals import stop_processes
from vlc_service.checkpoint_files import read_config
from vlc_service.server.cli import private_server_flags
from vlc_trainer.bench.options import RLBench


def namespace_of(task: str, seed: int) -> str:
    return f"bench-rl-loop-{task}-{seed}"


def loop_command(bench: RLBench, task: str, seed: int, endpoint: str) -> list[str]:
    checkpoint = bench.critic_of(task)[0]
    tasks = list(read_config(checkpoint).tasks) or ["mw50"]
    # Every LoopBench field is the vlc-loop flag of its name, passed even at its default (the
    # bench's defaults, not vlc-loop's, are the comparison's).
    return [sys.executable, "-m", "vlc_trainer.loop_cli", "--checkpoint", str(checkpoint),
            *flags_of(bench.loop, changed_only=False), "--tasks", ",".join(tasks),
            "--out", str(bench.run_dir(task, "vlc-loop", seed) / "loop"), "--namespace", namespace_of(task, seed),
            "--connect", endpoint, "--seed", str(seed), "--threads", "1", "--no-progress"]  # fmt: skip


def start_loop(bench: RLBench, task: str, seed: int, log) -> tuple[str, list[subprocess.Popen]]:
    """(the endpoint the run's actor connects to, [its server, its vlc-loop]), both up."""
    endpoint, namespace = free_loopback_endpoint(), namespace_of(task, seed)
    server = start_server(
        # the loop's own server follows the models its vlc-loop announces, and publishes its episodes
        private_server_flags(bench.critic_of(task)[0], endpoint, namespace, threads=1, device=bench.device,
                             follow_models=True, publish_episodes=True),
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


def round_summary(run_dir: pathlib.Path) -> dict | None:
    """What a vlc-loop run's rounds did (its loop/rounds.jsonl, round 0 being the reference); None before any."""
    path = run_dir / "loop" / "rounds.jsonl"
    lines = path.read_text().splitlines() if path.is_file() else []
    entries = [json.loads(line) for line in lines if line.strip()]
    rounds = [e for e in entries if e["round"] > 0]
    if not rounds:
        return None

    def present(name: str) -> list:
        return [r[name] for r in rounds if r.get(name) is not None]

    returns, ranking = present("served_failure_return_new"), present("served_ranking_new")
    return {
        "rounds": len(rounds), "published": sum(bool(r.get("version")) for r in rounds),
        "gate_refused": sum(not r["gate_passed"] for r in rounds),
        "new_successes": sum(r["new_successes"] for r in rounds), "episodes": sum(r["new_episodes"] for r in rounds),
        "served_failure_return_first": returns[0] if returns else None,
        "served_failure_return_last": returns[-1] if returns else None,
        "served_ranking_last": ranking[-1] if ranking else None,
        "val_r1_min": min(present("val_r1"), default=None), "reference_val_r1": entries[0].get("val_r1"),
        "relabelled_episodes": sum(present("relabelled_episodes")),
        "train_s_median": statistics.median(present("train_s")) if present("train_s") else None,
    }  # fmt: skip


def print_round_table(summaries: dict[str, dict | None]) -> None:
    rows = {run: s for run, s in summaries.items() if s}
    if not rows:
        return
    print("\n## vlc-loop rounds per run (loop/rounds.jsonl): the new failures' critic return per step as served, "
          "first -> last round; P(success > failure) of the last round that had both")  # fmt: skip
    print("| run | rounds (published / gate refused) | episodes (successes) | failures' return first -> last "
          "| P(success > failure) | offline val R@1 min (reference) | relabelled episodes | median round s |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")

    def f(x, spec=".3f"):
        return "n/a" if x is None else format(x, spec)

    for run, s in rows.items():
        print(f"| {run} | {s['rounds']} ({s['published']} / {s['gate_refused']}) | {s['episodes']} ({s['new_successes']}) "
              f"| {f(s['served_failure_return_first'], '+.3f')} -> {f(s['served_failure_return_last'], '+.3f')} "
              f"| {f(s['served_ranking_last'], '.2f')} | {f(s['val_r1_min'], '.2f')} ({f(s['reference_val_r1'], '.2f')}) "
              f"| {s['relabelled_episodes']} | {f(s['train_s_median'], '.0f')} |")  # fmt: skip
