"""`vlc-bench serve`: what a reward costs through vlc-server, against the model called in-process.

One run, one model (a checkpoint, default the shipped models/vlc-mw50), one torch thread
everywhere. Simulated actors are threads of this process, each a `RewardClient` used closed-loop:
publish a frame, wait for its Reward, publish the next (frames are random uint8 at the model's size: the
critic's cost does not depend on content). The server is a real `vlc-server` subprocess on
loopback. Compared in the same run:

- bus:       round trip actor -> vlc-server -> actor, per step (what an actor waits), and the
             steps/s of the same actors pipelined (--pipeline 2 in flight, as vlc-actor can);
- floor:     the streaming scorer called in-process, one new frame per step and per actor
             (cached features; all actors' steps in one batch, as the server batches);
- re-encode: the official code's way, the whole 12-frame window through the model at
             every step, one call per actor, and one call for all actors; ratios are taken
             against whichever of the two is faster.

Plus the latency at step 10 vs step 490 of a 500-step episode, the server's resident
memory per live episode (RSS growth over many open episodes, from /proc), and what the live
Rerun view costs: steps/s of --rerun-actors closed-loop actors against a server with
`--rerun off`, `save:` (an .rrd in a temporary directory) and `serve` (no viewer attached),
a fresh server per mode and repeat, the modes interleaved (--rerun-only runs just that part),
and the server's own CPU time per step in each mode (all its threads, from /proc: what the
view costs the server, which its throughput on two shared cores can hide).

The parts: serve_actors (the simulated actors), serve_baselines (the model in-process),
serve_phases (each measurement on a real server), serve_report (the table).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch

from vlc_client.bus import BusConfig, free_loopback_endpoint, open_session
from vlc_client.signals import stop_processes
from vlc_service import checkpoint
from vlc_service.settings import Inference
from vlc_service.streaming import LoadedModel
from vlc_trainer.bench.options import ServeBench
from vlc_trainer.bench.results import write_json
from vlc_trainer.bench.serve_actors import ActorProcesses, SimActor, random_frames, run_actors
from vlc_trainer.bench.serve_baselines import in_process_floor
from vlc_trainer.bench.serve_phases import (
    actors_row,
    latency_by_step,
    memory_per_episode,
    rerun_cost,
    start_bench_server,
    wait_for_bench_server,
)
from vlc_trainer.bench.serve_report import print_rerun, print_table


def run(bench: ServeBench) -> dict[str, Any]:
    torch.set_num_threads(bench.threads)
    critic, config = checkpoint.load(bench.checkpoint, device=bench.device)
    model = LoadedModel(critic, config.version, config, inference=Inference(graph=bench.graph, bf16=bench.bf16))
    model.warm_up()
    frames = random_frames(model.frame_size)
    results: dict[str, Any] = {
        "model": model.version,
        "threads": bench.threads,
        "device": bench.device,
        "graph": bench.graph,
        "bf16": bench.bf16,
        "batch_delay_ms": bench.batch_delay_ms,
        "actor_processes": bench.actor_processes,
        "rows": [],
    }
    if bench.rerun_only:
        results["rerun"] = rerun_cost(bench, frames)
    else:
        results.update(measure_on_one_server(bench, model, frames))
        for name in bench.peers:
            merge_rows(results["rows"], peer_rows(bench, model, frames, name))
        if bench.rerun_modes:
            results["rerun"] = rerun_cost(bench, frames)  # servers of its own, one per mode
        print_table(results)
    if "rerun" in results:
        print_rerun(results["rerun"])
    write_json(bench.json_out, results)
    return results


PEER_MODULES = {"http": "vlc_trainer.bench.serve_http", "ray": "vlc_trainer.bench.serve_ray"}


def peer_rows(bench: ServeBench, model: LoadedModel, frames: np.ndarray, name: str) -> list[dict[str, Any]]:
    """A peer server (serve_http.py, serve_ray.py) on the same checkpoint, actors and steps, after ours."""
    from vlc_trainer.bench.serve_http import HTTPPeer, http_rows

    port = int(free_loopback_endpoint().rsplit(":", 1)[1])
    peer = HTTPPeer(str(bench.checkpoint), port, bench.threads, module=PEER_MODULES[name], graph=bench.graph)
    try:
        return http_rows(peer, model.frames, frames, bench.actors, bench.steps, bench.repeats, bench.pipeline, name)
    finally:
        peer.close()


def merge_rows(rows: list[dict[str, Any]], extra: list[dict[str, Any]]) -> None:
    """Add a peer's figures to the row of the same actor count."""
    by_actors = {r["actors"]: r for r in extra}
    for row in rows:
        row.update({k: v for k, v in by_actors.get(row["actors"], {}).items() if k != "actors"})


def measure_on_one_server(bench: ServeBench, model: LoadedModel, frames: np.ndarray) -> dict[str, Any]:
    """The table's rows per actor count, the latency by step index and the memory per episode,
    all against one server."""
    endpoint = free_loopback_endpoint()
    server = start_bench_server(bench, endpoint)
    session = open_session(BusConfig(connect=(endpoint,)))
    try:
        wait_for_bench_server(session, server)
        if bench.actor_processes:  # the workers hold sim-0..; this one is for the long and memory runs
            pool = [SimActor(session, "sim-main")]
        else:
            pool = [SimActor(session, f"sim-{i}") for i in range(max(bench.actors))]
        workers = (ActorProcesses(endpoint, max(bench.actors), bench.actor_processes, model.frame_size)
                   if bench.actor_processes else None)  # fmt: skip

        def actors_run(n: int, tag: str, depth: int) -> tuple[list[float], float]:
            if workers is not None:
                return workers.run(n, bench.steps, tag, depth)
            return run_actors(pool[:n], frames, bench.steps, tag, depth)

        time.sleep(0.3)  # subscriptions reach the server
        run_actors(pool[:1], frames, 30, "warm")
        in_process_floor(model, frames, 1, 30)
        measured: dict[str, Any] = {"rows": []}
        for n in bench.actors:
            measured["rows"].append(actors_row(bench, model, frames, n, actors_run))
            print(f"  {n} actors: {measured['rows'][-1]}", flush=True)
        measured["latency_by_step"] = latency_by_step(bench, pool[0], frames)
        measured["memory"] = memory_per_episode(bench, session, server, pool[0], frames, model.model.config.width)
        for actor in pool:
            actor.close()
        if workers is not None:
            workers.close()
    finally:
        session.close()
        stop_processes([server], timeout=20)
    return measured
