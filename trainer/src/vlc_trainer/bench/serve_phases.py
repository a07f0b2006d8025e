"""The measurement phases of `vlc-bench serve`, each against a real `vlc-server` subprocess on
loopback: per actor count the bus against the in-process baselines, the latency by step
index, the memory per live episode, and what the live Rerun view costs (a fresh server per
--rerun mode and repeat, the modes interleaved, so that a drift of the shared machine's load
spreads over all of them).
"""

from __future__ import annotations

import statistics
import subprocess
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import zenoh

from vlc_client import server_process
from vlc_client.bus import BusConfig, free_loopback_endpoint, open_session
from vlc_client.signals import stop_processes
from vlc_service.server.cli import private_server_flags
from vlc_service.settings import Batching, Inference, Limits
from vlc_service.streaming import LoadedModel
from vlc_trainer.bench.proc import cpu_seconds, rss_bytes
from vlc_trainer.bench.serve_actors import NS, SimActor, run_actors
from vlc_trainer.bench.serve_baselines import in_process_floor, re_encode

if TYPE_CHECKING:
    from vlc_trainer.bench.options import ServeBench

SERVER_ID = "bench"

ActorsRun = Callable[[int, str, int], tuple[list[float], float]]
"""(actors, episode tag, pipeline depth) -> (every step's latency, steps/s), whether the
simulated actors are threads of the bench or processes of their own."""


def start_bench_server(bench: ServeBench, endpoint: str, rerun: str = "off") -> subprocess.Popen:
    """The bench's vlc-server on `endpoint`, with room for every episode of the memory phase.

    Its stderr is piped so that a failed start is quoted; at --log-level warning it writes too
    little to fill the pipe.
    """
    argv = private_server_flags(
        bench.checkpoint, endpoint, NS, server_id=SERVER_ID, threads=bench.threads, rerun=rerun, device=bench.device,
        batching=Batching(batch_delay_ms=bench.batch_delay_ms), inference=Inference(graph=bench.graph, bf16=bench.bf16),
        # the memory phase's first episodes idle for minutes: none may be evicted
        limits=Limits(max_episodes=max(1024, bench.memory_episodes + 64), episode_ttl_s=86400),
    )  # fmt: skip
    return server_process.start_server(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def wait_for_bench_server(session: zenoh.Session, server: subprocess.Popen) -> None:
    server_process.wait_for_server(session, NS, server, server_id=SERVER_ID, timeout=120)


def pct(data: list[float], q: float) -> float:
    """The q-th percentile of latencies in seconds, in ms."""
    return float(np.percentile(np.asarray(data) * 1000, q))


def actors_row(bench: ServeBench, model: LoadedModel, frames: np.ndarray, n: int, actors_run: ActorsRun) -> dict:
    """One row of the table: n actors on the bus (closed loop, pipelined) against the floor and
    re-encoding in-process, each the median over --repeats, the phases interleaved per repeat."""
    bus, piped, floor, slow, slow_b = [], [], [], [], []
    for r in range(bench.repeats):
        lat, rate = actors_run(n, f"n{n}-r{r}", 0)
        bus.append((pct(lat, 50), pct(lat, 99), rate))
        piped.append(actors_run(n, f"p{n}-r{r}", bench.pipeline)[1])
        lat, rate = in_process_floor(model, frames, n, bench.steps)
        floor.append((pct(lat, 50), pct(lat, 99), rate))
        slow.append(re_encode(model, frames, n, min(bench.steps, 60), batched=False))
        slow_b.append(re_encode(model, frames, n, min(bench.steps, 60), batched=True))
    med = lambda rows, k: round(statistics.median(r[k] for r in rows), 2)  # noqa: E731
    return {
        "actors": n,
        "bus_p50_ms": med(bus, 0),
        "bus_p99_ms": med(bus, 1),
        "bus_steps_per_s": med(bus, 2),
        "bus_pipelined_steps_per_s": round(statistics.median(piped), 2),
        "floor_p50_ms": med(floor, 0),
        "floor_p99_ms": med(floor, 1),
        "floor_steps_per_s": med(floor, 2),
        "reencode_steps_per_s": round(statistics.median(slow), 2),
        "reencode_batched_steps_per_s": round(statistics.median(slow_b), 2),
    }


def latency_by_step(bench: ServeBench, actor: SimActor, frames: np.ndarray) -> dict[str, Any]:
    """Latency near the start vs near the end of a --long-steps episode: does a step cost more
    as the episode grows?"""
    long_lat = [actor.episode(f"long-{r}", frames, bench.long_steps) for r in range(bench.repeats)]
    early = [lat for run_ in long_lat for lat in run_[5:16]]
    late = [lat for run_ in long_lat for lat in run_[-16:-5]]
    return {
        "steps": bench.long_steps,
        "p50_ms_steps_5_15": round(pct(early, 50), 2),
        "p50_ms_last_steps": round(pct(late, 50), 2),
    }


def memory_per_episode(
    bench: ServeBench, session: zenoh.Session, server: subprocess.Popen, actor: SimActor, frames: np.ndarray,
    feature_width: int,
) -> dict[str, Any]:  # fmt: skip
    """The server's RSS growth over --memory-episodes episodes left open, against the state its
    status says they hold. RSS also moves with what the allocator keeps or returns after the
    earlier phases (it fell by 100 MB over 256 episodes once), so the growth over the second
    half of the episodes, opened once the first half has warmed the allocator, is given too."""
    base = rss_bytes(server.pid)
    half = bench.memory_episodes // 2
    for e in range(bench.memory_episodes):
        if e == half:
            middle = rss_bytes(server.pid)
        actor.episode(f"mem-{e}", frames, bench.memory_steps, last=False)
    grown = rss_bytes(server.pid)
    status = server_process.query_status(session, NS, timeout=10)
    if status is None:
        raise RuntimeError("the bench's vlc-server did not answer its status query")
    return {
        "episodes": int(status.live_episodes),
        "steps_each": bench.memory_steps,
        "rss_base_mb": round(base / 2**20, 1),
        "rss_open_mb": round(grown / 2**20, 1),
        "rss_kb_per_episode": round((grown - base) / max(1, status.live_episodes) / 1024, 1),
        "rss_kb_per_episode_second_half": round((grown - middle) / (bench.memory_episodes - half) / 1024, 1),
        "state_kb_per_episode": round(status.state_bytes / max(1, status.live_episodes) / 1024, 1),
        "feature_kb_per_step": round(feature_width * 4 / 1024, 2),
    }


def rerun_cost(bench: ServeBench, frames: np.ndarray) -> dict[str, Any]:
    """Closed-loop steps/s of --rerun-actors actors per --rerun mode: medians, and the cost vs off."""
    import tempfile

    rates: dict[str, list[float]] = {mode: [] for mode in bench.rerun_modes}
    cpu: dict[str, list[float]] = {mode: [] for mode in bench.rerun_modes}  # server CPU ms per step
    with tempfile.TemporaryDirectory(prefix="vlc-bench-rerun-") as tmp:
        for r in range(bench.repeats):
            for mode in bench.rerun_modes:
                spec = {"save": f"save:{tmp}/r{r}.rrd", "serve": "serve:{}:{}".format(
                    *(free_loopback_endpoint().rsplit(":", 1)[1] for _ in range(2)))}.get(mode, mode)  # fmt: skip
                endpoint = free_loopback_endpoint()
                server = start_bench_server(bench, endpoint, spec)
                session = open_session(BusConfig(connect=(endpoint,)))
                try:
                    wait_for_bench_server(session, server)
                    pool = [SimActor(session, f"rr-{i}") for i in range(bench.rerun_actors)]
                    time.sleep(0.3)
                    run_actors(pool, frames, 20, f"warm-{mode}-{r}")
                    before = cpu_seconds(server.pid)
                    rates[mode].append(run_actors(pool, frames, bench.steps, f"{mode}-{r}")[1])
                    cpu[mode].append(1000 * (cpu_seconds(server.pid) - before) / (bench.steps * len(pool)))
                    for actor in pool:
                        actor.close()
                finally:
                    session.close()
                    stop_processes([server], timeout=20)
                print(f"  rerun {mode}, repeat {r}: {rates[mode][-1]:.1f} steps/s, "
                      f"server CPU {cpu[mode][-1]:.3f} ms/step", flush=True)  # fmt: skip
    medians = {mode: round(statistics.median(v), 1) for mode, v in rates.items()}
    cpu_medians = {mode: round(statistics.median(v), 4) for mode, v in cpu.items()}
    base, cpu_base = medians.get("off"), cpu_medians.get("off")
    return {
        "actors": bench.rerun_actors,
        "steps_per_s": medians,
        "all": {mode: [round(x, 1) for x in v] for mode, v in rates.items()},
        "cost_vs_off_pct": {m: round(100 * (1 - v / base), 1) for m, v in medians.items() if base and m != "off"},
        # The server's own CPU time per step (all threads): what the view costs it, even where
        # idle cores keep the throughput up.
        "server_cpu_ms_per_step": cpu_medians,
        "cpu_cost_vs_off_pct": {
            m: round(100 * (v / cpu_base - 1), 1) for m, v in cpu_medians.items() if cpu_base and m != "off"
        },
    }
