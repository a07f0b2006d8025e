"""`vlc-bench soak`: many actor processes for many steps against one real vlc-server.

Each actor (bench/soak_actor.py, a process of its own) publishes raw observations and logs
every answer it receives; the bench then counts what must all be 0 (answers lost, answered
twice, or out of step order within an episode), the latency p50/p99 in windows over the run,
the server's RSS over the run (growth per 1,000 steps, overall and after the warm-up), and the episodes opened
against the ones the server still holds at the end (each ends with `last`, so all are freed).
"""

from __future__ import annotations

import collections
import json
import pathlib
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any

import tqdm

from vlc_client import server_process
from vlc_client.bus import BusConfig, free_loopback_endpoint, open_session
from vlc_service import checkpoint
from vlc_service.server.cli import private_server_flags
from vlc_service.settings import Limits
from vlc_trainer.bench.options import SoakBench
from vlc_trainer.bench.proc import rss_bytes
from vlc_trainer.bench.results import config_json, write_json
from vlc_trainer.bench.serve_phases import pct

NS = "soak"


def run(bench: SoakBench) -> dict[str, Any]:
    size = checkpoint.read_config(bench.checkpoint).render.width
    endpoint = free_loopback_endpoint()
    argv = private_server_flags(bench.checkpoint, endpoint, NS, server_id="soak",
                                limits=Limits(max_episodes=max(1024, 2 * bench.actors)))  # fmt: skip
    server = server_process.start_server(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    session = open_session(BusConfig(connect=(endpoint,)))
    try:
        server_process.wait_for_server(session, NS, server, server_id="soak", timeout=120)
        rss_start = rss_bytes(server.pid)
        rss_over_time: list[tuple[float, int]] = []
        stop = threading.Event()
        sampler = threading.Thread(target=sample_rss, args=(server.pid, bench.window_s, stop, rss_over_time))
        sampler.start()
        try:
            with tempfile.TemporaryDirectory(prefix="vlc-soak-") as tmp:
                logs = run_actors(bench, endpoint, size, pathlib.Path(tmp))
        finally:
            stop.set()
            sampler.join()
        status = server_process.query_status(session, NS, timeout=5.0)
        rss_end = rss_bytes(server.pid)
    finally:
        session.close()
        server.terminate()
        server.wait(timeout=30)
    start = rss_over_time[0][0] if rss_over_time else 0.0
    results = {"config": config_json(bench), **count(logs, bench), "rss_start_bytes": rss_start, "rss_end_bytes": rss_end,
               "live_episodes_at_end": status.live_episodes if status else None,
               "rss_over_time": [{"at_s": round(t - start, 1), "rss_mib": round(b / (1 << 20))} for t, b in rss_over_time]}  # fmt: skip
    total = bench.actors * bench.steps
    results["rss_growth_bytes_per_1000_steps"] = round((rss_end - rss_start) / total * 1000)
    results["rss_steady_growth_bytes_per_1000_steps"] = steady_growth(rss_over_time, rss_end, logs)
    print_table(results)
    write_json(bench.json_out, results)
    return results


def sample_rss(pid: int, every_s: float, stop: threading.Event, into: list[tuple[float, int]]) -> None:
    """(monotonic time, the server's RSS) every `every_s` seconds until `stop`: does memory level off?"""
    while True:
        into.append((time.monotonic(), rss_bytes(pid)))
        if stop.wait(every_s):
            return


def steady_growth(rss_over_time: list[tuple[float, int]], rss_end: int, logs: list[dict]) -> int | None:
    """RSS growth per 1,000 answered steps after the first quarter of the run (the warm-up excluded).

    The first seconds fill the allocator's pools and the first batches' buffers, a one-off
    step up; a leak is what keeps growing afterwards. Answer times are time.monotonic() of the
    actor processes, the same clock as the samples (CLOCK_MONOTONIC is system-wide).
    """
    if len(rss_over_time) < 4:
        return None
    start, end = rss_over_time[0][0], rss_over_time[-1][0]
    cut_at, cut_rss = next((t, b) for t, b in rss_over_time if t >= start + (end - start) / 4)
    after = sum(1 for log in logs for *_, received in log["answers"] if received >= cut_at)
    return round((rss_end - cut_rss) / after * 1000) if after else None


def run_actors(bench: SoakBench, endpoint: str, size: int, tmp: pathlib.Path) -> list[dict]:
    """Start every actor process, wait for all, return their logs."""
    argv = [sys.executable, "-m", "vlc_trainer.bench.soak_actor", "--endpoint", endpoint, "--namespace", NS,
            "--steps", str(bench.steps), "--episode-steps", str(bench.episode_steps), "--size", str(size),
            "--in-flight", str(bench.in_flight)]  # fmt: skip
    processes = [subprocess.Popen([*argv, "--actor-id", f"soak-{i}", "--out", str(tmp / f"soak-{i}.json")],
                                  stderr=subprocess.PIPE, text=True) for i in range(bench.actors)]  # fmt: skip
    try:
        for process in tqdm.tqdm(processes, desc="soak actors", unit="actor", file=sys.stderr):
            _, err = process.communicate(timeout=3600)
            if process.returncode != 0:
                raise RuntimeError(f"a soak actor failed ({process.returncode}): {err[-1000:]}")
    finally:
        for process in processes:
            if process.poll() is None:
                process.kill()
    return [json.loads((tmp / f"soak-{i}.json").read_text()) for i in range(bench.actors)]


def count(logs: list[dict], bench: SoakBench) -> dict[str, Any]:
    """Lost, duplicated and out-of-order answers over every actor, and latency by window."""
    lost = duplicated = out_of_order = errors = 0
    samples: list[tuple[float, float]] = []  # (sent at, latency)
    for log in logs:
        sent_at = {(e, t): at for e, t, at in log["sent"]}
        seen: collections.Counter = collections.Counter()
        last_step: dict[str, int] = {}
        for kind, episode, step, received in log["answers"]:
            seen[(episode, step)] += 1
            errors += kind == "error"
            out_of_order += step < last_step.get(episode, -1)
            last_step[episode] = max(step, last_step.get(episode, -1))
            if seen[(episode, step)] == 1 and (episode, step) in sent_at:
                samples.append((sent_at[(episode, step)], received - sent_at[(episode, step)]))
        duplicated += sum(n - 1 for n in seen.values() if n > 1)
        lost += sum(1 for key in sent_at if key not in seen) + (bench.steps - len(log["sent"]))
    start = min(at for at, _ in samples) if samples else 0.0
    windows: dict[int, list[float]] = collections.defaultdict(list)
    for at, latency in samples:
        windows[int((at - start) // bench.window_s)].append(latency)
    over_time = [{"from_s": w * bench.window_s, "steps": len(v), "p50_ms": round(pct(v, 50), 2),
                  "p99_ms": round(pct(v, 99), 2)} for w, v in sorted(windows.items())]  # fmt: skip
    latencies = [latency for _, latency in samples]
    wall = max(at + latency for at, latency in samples) - start if samples else 0.0
    return {"observations": sum(len(log["sent"]) for log in logs), "lost": lost, "duplicated": duplicated,
            "out_of_order": out_of_order, "errors": errors, "episodes_opened": len(logs) * -(-bench.steps //
            bench.episode_steps), "p50_ms": round(pct(latencies, 50), 2) if latencies else None,
            "p99_ms": round(pct(latencies, 99), 2) if latencies else None, "wall_s": round(wall, 1),
            "steps_per_s": round(len(latencies) / wall, 1) if wall else None, "over_time": over_time}  # fmt: skip


def print_table(r: dict[str, Any]) -> None:
    c = r["config"]
    print(f"\n## Soak: {c['actors']} actor processes x {c['steps']} steps ({r['observations']} observations, "
          f"{r['wall_s']} s, {r['steps_per_s']} steps/s)\n")  # fmt: skip
    print("| lost | duplicated | out of order | errors | p50 ms | p99 ms | RSS start -> end | growth per 1000 steps "
          "| after the first quarter | episodes opened / live at end |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|")
    mib = 1 << 20
    print(f"| {r['lost']} | {r['duplicated']} | {r['out_of_order']} | {r['errors']} | {r['p50_ms']} | {r['p99_ms']} "
          f"| {r['rss_start_bytes'] / mib:.0f} -> {r['rss_end_bytes'] / mib:.0f} MiB "
          f"| {r['rss_growth_bytes_per_1000_steps'] / 1024:.1f} KiB | {kib(r['rss_steady_growth_bytes_per_1000_steps'])} "
          f"| {r['episodes_opened']} / "
          f"{r['live_episodes_at_end']} |")  # fmt: skip
    print("\n| from s | steps | p50 ms | p99 ms |\n|---|---|---|---|")
    for w in r["over_time"]:
        print(f"| {w['from_s']:g} | {w['steps']} | {w['p50_ms']} | {w['p99_ms']} |")
    print("\nserver RSS over time: " + ", ".join(f"{x['at_s']:g} s {x['rss_mib']} MiB" for x in r["rss_over_time"]))
    print(f"\n(measured {time.strftime('%Y-%m-%d')})")


def kib(n: int | None) -> str:
    return "n/a" if n is None else f"{n / 1024:.1f} KiB"
