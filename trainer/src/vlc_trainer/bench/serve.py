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
"""

from __future__ import annotations

import collections
import dataclasses
import json
import pathlib
import statistics
import subprocess
import sys
import threading
import time
from typing import Any

import numpy as np
import torch
import zenoh

from vlc_client import keys
from vlc_client.bus import BusConfig, free_loopback_endpoint, open_session
from vlc_client.proto import Status
from vlc_client.reward_client import RewardClient
from vlc_client.signals import stop_processes
from vlc_service import checkpoint
from vlc_service.model.critic import window
from vlc_service.streaming import LoadedModel, StepInput, StreamingScorer

NS = "bench"
CAPTION = "open the drawer"


@dataclasses.dataclass(frozen=True)
class ServeBench:
    """Measure vlc-server latency and throughput against in-process baselines."""

    checkpoint: pathlib.Path = checkpoint.default_checkpoint()
    """The model to serve (default: the shipped models/vlc-mw50)."""
    actors: tuple[int, ...] = (1, 4, 16)
    """Numbers of concurrent simulated actors."""
    steps: int = 200
    """Steps per actor per repeat."""
    repeats: int = 3
    """Repeats of each measurement (medians are reported)."""
    long_steps: int = 500
    """Length of the episode for the latency-vs-step-index check."""
    memory_episodes: int = 128
    """Live episodes opened for the memory-per-episode figure."""
    memory_steps: int = 100
    """Steps of each of those episodes."""
    threads: int = 1
    """Torch threads, for the server and the in-process baselines alike."""
    pipeline: int = 2
    """Observations in flight per actor in the pipelined runs (as vlc-actor --pipeline)."""
    batch_delay_ms: float = 2.0
    """The server's --batch-delay-ms."""
    actor_processes: int = 0
    """Run the simulated actors in this many processes of their own (0: threads of this process)."""
    rerun_modes: tuple[str, ...] = ("off", "save", "serve")
    """--rerun modes compared for the cost of the live view (empty: skip)."""
    rerun_actors: int = 16
    """Actors in the Rerun-cost runs."""
    rerun_only: bool = False
    """Run only the Rerun-cost comparison."""
    json_out: pathlib.Path | None = None
    """Also write the results as JSON here."""


class SimActor:
    """A closed-loop actor on the real client library: one observation out, wait for its reward, repeat."""

    def __init__(self, session: zenoh.Session, actor_id: str) -> None:
        self.actor_id = actor_id
        self.client = RewardClient(session, actor_id, NS, timeout=30)

    def episode(self, episode_id: str, frames: np.ndarray, steps: int, last: bool = True) -> list[float]:
        """Latency (s) of each step: from publishing the observation to holding its reward."""
        latencies = []
        for t in range(steps):
            frame = frames[t % len(frames)]
            start = time.perf_counter()
            self.client.reward(episode_id, t, frame, CAPTION, last=last and t == steps - 1)
            latencies.append(time.perf_counter() - start)
        return latencies

    def pipelined(self, episode_id: str, frames: np.ndarray, steps: int, depth: int) -> None:
        """As `vlc-actor --pipeline depth`: up to `depth` observations await their rewards."""
        waiting: collections.deque = collections.deque()
        for t in range(steps):
            frame = frames[t % len(frames)]
            waiting.append(self.client.submit(episode_id, t, frame, CAPTION, last=t == steps - 1))
            while len(waiting) >= depth:
                waiting.popleft().result(timeout=30)
        for future in waiting:
            future.result(timeout=30)

    def close(self) -> None:
        self.client.close()


def run_actors(
    actors: list[SimActor], frames: np.ndarray, steps: int, tag: str, depth: int = 0
) -> tuple[list[float], float]:
    """All actors at once, one episode each: (every step's latency, total steps/s).

    depth 0: closed loop (each step waits for its reward); depth > 0: pipelined, no latencies.
    """
    results: list[list[float]] = [[] for _ in actors]
    errors: list[BaseException] = []

    def go(i: int) -> None:
        try:
            if depth:
                actors[i].pipelined(f"{tag}-{i}", frames, steps, depth)
            else:
                results[i] = actors[i].episode(f"{tag}-{i}", frames, steps)
        except BaseException as err:  # surfaced below, after the join
            errors.append(err)

    threads = [threading.Thread(target=go, args=(i,)) for i in range(len(actors))]
    start = time.perf_counter()
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    wall = time.perf_counter() - start
    if errors:
        raise errors[0]
    return [x for r in results for x in r], len(actors) * steps / wall


class ActorProcesses:
    """Simulated actors spread over worker processes (actor i in worker i mod P), so that their
    Python does not share one interpreter lock: closer to real actors, one process each."""

    def __init__(self, endpoint: str, count: int, processes: int, image_size: int) -> None:
        import multiprocessing

        context = multiprocessing.get_context("spawn")  # Zenoh: never fork after a session opened
        self.results = context.Queue()
        self.commands = [context.Queue() for _ in range(processes)]
        self.workers = [
            context.Process(target=_actor_worker, args=(endpoint, list(range(w, count, processes)), image_size,
                                                        self.commands[w], self.results), daemon=True)
            for w in range(processes)
        ]  # fmt: skip
        for worker in self.workers:
            worker.start()
        for _ in self.workers:
            self.results.get(timeout=120)  # each says it is ready

    def run(self, n: int, steps: int, tag: str, depth: int = 0) -> tuple[list[float], float]:
        for commands in self.commands:
            commands.put((n, steps, tag, depth))
        replies = [self.results.get(timeout=600) for _ in self.workers]
        errors = [r["error"] for r in replies if r.get("error")]
        if errors:
            raise RuntimeError(f"an actor process failed: {errors[0]}")
        spans = [r for r in replies if r["steps"]]
        wall = max(r["end"] for r in spans) - min(r["start"] for r in spans)
        return [x for r in spans for x in r["latencies"]], sum(r["steps"] for r in spans) / wall

    def close(self) -> None:
        for commands in self.commands:
            commands.put(None)
        for worker in self.workers:
            worker.join(timeout=30)


def _actor_worker(endpoint: str, ids: list[int], image_size: int, commands, results) -> None:
    session = open_session(BusConfig(connect=(endpoint,)))
    actors = [(i, SimActor(session, f"sim-{i}")) for i in ids]
    frames = np.random.default_rng(0).integers(0, 256, (64, image_size, image_size, 3), dtype=np.uint8)
    time.sleep(0.3)  # subscriptions reach the server
    results.put({"ready": True})
    while (command := commands.get()) is not None:
        n, steps, tag, depth = command
        mine = [a for i, a in actors if i < n]
        try:
            start = time.perf_counter()
            latencies, _ = run_actors(mine, frames, steps, tag, depth) if mine else ([], 0.0)
            results.put({"steps": len(mine) * steps, "latencies": latencies, "start": start,
                         "end": time.perf_counter()})  # fmt: skip
        except Exception as err:
            results.put({"error": repr(err), "steps": 0})
    for _, actor in actors:
        actor.close()
    session.close()


def in_process_floor(model: LoadedModel, frames: np.ndarray, actors: int, steps: int) -> tuple[list[float], float]:
    """The streaming scorer in-process: per round, one new frame of every actor in one batch."""
    scorer = StreamingScorer(model)
    latencies = []
    start = time.perf_counter()
    for t in range(steps):
        items = [StepInput(f"a{i}", "e", t, CAPTION, frames[t % len(frames)], t == steps - 1) for i in range(actors)]
        t0 = time.perf_counter()
        scorer.process(items)
        latencies.append(time.perf_counter() - t0)
    return latencies, actors * steps / (time.perf_counter() - start)


@torch.no_grad()
def re_encode(model: LoadedModel, frames: np.ndarray, actors: int, steps: int, batched: bool) -> float:
    """The official way: the whole 12-frame window through the model at every step; steps/s."""
    critic = model.model
    start = time.perf_counter()
    for t in range(steps):
        clip = torch.from_numpy(frames[[i % len(frames) for i in window(t, model.frames)]])  # (F, H, W, 3)
        if batched:
            critic(clip.unsqueeze(0).expand(actors, *clip.shape), [CAPTION] * actors)  # (actors, 12)
        else:
            for _ in range(actors):
                critic(clip.unsqueeze(0), [CAPTION])  # (1, 12)
    return actors * steps / (time.perf_counter() - start)


def rss_bytes(pid: int) -> int:
    for line in pathlib.Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise RuntimeError(f"no VmRSS for pid {pid}")


def cpu_seconds(pid: int) -> float:
    """CPU time of a process's live threads (Rerun's included), to the nanosecond, from /proc.

    Per-thread schedstat rather than /proc/PID/stat, whose 10 ms ticks read 0 over a short run.
    """
    total = 0
    for task in pathlib.Path(f"/proc/{pid}/task").iterdir():
        try:
            total += int((task / "schedstat").read_text().split()[0])  # ns on the CPU
        except (FileNotFoundError, ProcessLookupError):  # the thread ended meanwhile
            pass
    return total / 1e9


def pct(data: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(data) * 1000, q))


def start_server(bench: ServeBench, endpoint: str, rerun: str = "off") -> subprocess.Popen:
    argv = [sys.executable, "-m", "vlc_service.server.cli", "--checkpoint", str(bench.checkpoint),
            "--listen", endpoint, "--namespace", NS, "--server-id", "bench", "--threads", str(bench.threads),
            "--no-follow-models", "--log-level", "warning", "--batch-delay-ms", str(bench.batch_delay_ms),
            "--max-episodes", str(max(1024, bench.memory_episodes + 64)), "--rerun", rerun]  # fmt: skip
    return subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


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
                server = start_server(bench, endpoint, spec)
                session = open_session(BusConfig(connect=(endpoint,)))
                try:
                    wait_for_server(session, server)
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


def wait_for_server(session: zenoh.Session, server: subprocess.Popen, timeout: float = 120) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if server.poll() is not None:
            raise RuntimeError(f"vlc-server exited: {server.stderr.read()}")
        if any(r.ok is not None for r in session.liveliness().get(keys.alive_server(NS, "bench"), timeout=0.5)):
            return
        time.sleep(0.1)
    raise RuntimeError("vlc-server did not come up")


def run(bench: ServeBench) -> dict[str, Any]:
    torch.set_num_threads(bench.threads)
    critic, config = checkpoint.load(bench.checkpoint)
    model = LoadedModel(critic, config["version"], config)
    size = model.image_size
    frames = np.random.default_rng(0).integers(0, 256, (64, size, size, 3), dtype=np.uint8)
    results: dict[str, Any] = {
        "model": model.version,
        "threads": bench.threads,
        "batch_delay_ms": bench.batch_delay_ms,
        "actor_processes": bench.actor_processes,
        "rows": [],
    }

    if bench.rerun_only:
        results["rerun"] = rerun_cost(bench, frames)
        print_rerun(results["rerun"])
        write_json(bench.json_out, results)
        return results
    endpoint = free_loopback_endpoint()
    server = start_server(bench, endpoint)
    session = open_session(BusConfig(connect=(endpoint,)))
    try:
        wait_for_server(session, server)
        if bench.actor_processes:  # the workers hold sim-0..; this one is for the long and memory runs
            pool = [SimActor(session, "sim-main")]
        else:
            pool = [SimActor(session, f"sim-{i}") for i in range(max(bench.actors))]
        workers = (ActorProcesses(endpoint, max(bench.actors), bench.actor_processes, size)
                   if bench.actor_processes else None)  # fmt: skip

        def actors_run(n: int, tag: str, depth: int = 0) -> tuple[list[float], float]:
            if workers is not None:
                return workers.run(n, bench.steps, tag, depth)
            return run_actors(pool[:n], frames, bench.steps, tag, depth)

        time.sleep(0.3)  # subscriptions reach the server
        run_actors(pool[:1], frames, 30, "warm")
        in_process_floor(model, frames, 1, 30)
        for n in bench.actors:
            bus, piped, floor, slow, slow_b = [], [], [], [], []
            for r in range(bench.repeats):
                lat, rate = actors_run(n, f"n{n}-r{r}")
                bus.append((pct(lat, 50), pct(lat, 99), rate))
                piped.append(actors_run(n, f"p{n}-r{r}", depth=bench.pipeline)[1])
                lat, rate = in_process_floor(model, frames, n, bench.steps)
                floor.append((pct(lat, 50), pct(lat, 99), rate))
                slow.append(re_encode(model, frames, n, min(bench.steps, 60), batched=False))
                slow_b.append(re_encode(model, frames, n, min(bench.steps, 60), batched=True))
            med = lambda rows, k: round(statistics.median(r[k] for r in rows), 2)  # noqa: E731
            row = {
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
            results["rows"].append(row)
            print(f"  {n} actors: {row}", flush=True)

        long_lat = []
        for r in range(bench.repeats):
            long_lat.append(pool[0].episode(f"long-{r}", frames, bench.long_steps))
        early = [lat for run_ in long_lat for lat in run_[5:16]]
        late = [lat for run_ in long_lat for lat in run_[-16:-5]]
        results["latency_by_step"] = {
            "steps": bench.long_steps,
            "p50_ms_steps_5_15": round(pct(early, 50), 2),
            "p50_ms_last_steps": round(pct(late, 50), 2),
        }

        base = rss_bytes(server.pid)
        open_actor = pool[0]
        for e in range(bench.memory_episodes):
            open_actor.episode(f"mem-{e}", frames, bench.memory_steps, last=False)
        grown = rss_bytes(server.pid)
        (reply,) = [r.ok for r in session.get(keys.status(NS), timeout=10) if r.ok is not None]
        status = Status.FromString(reply.payload.to_bytes())
        results["memory"] = {
            "episodes": int(status.live_episodes),
            "steps_each": bench.memory_steps,
            "rss_base_mb": round(base / 2**20, 1),
            "rss_open_mb": round(grown / 2**20, 1),
            "rss_kb_per_episode": round((grown - base) / bench.memory_episodes / 1024, 1),
            "state_kb_per_episode": round(status.state_bytes / max(1, status.live_episodes) / 1024, 1),
            "feature_kb_per_step": round(critic.config.width * 4 / 1024, 2),
        }
        for actor in pool:
            actor.close()
        if workers is not None:
            workers.close()
    finally:
        session.close()
        stop_processes([server], timeout=20)
    if bench.rerun_modes:
        results["rerun"] = rerun_cost(bench, frames)
    print_table(results)
    if "rerun" in results:
        print_rerun(results["rerun"])
    write_json(bench.json_out, results)
    return results


def print_rerun(rerun: dict[str, Any]) -> None:
    cells = ", ".join(f"{m} {v}" for m, v in rerun["steps_per_s"].items())
    costs = ", ".join(f"{m} {v}%" for m, v in rerun["cost_vs_off_pct"].items())
    print(f"\nRerun view, {rerun['actors']} actors closed loop, steps/s (medians): {cells}; cost vs off: {costs} "
          "(goal <= 5%)")  # fmt: skip
    cells = ", ".join(f"{m} {v}" for m, v in rerun["server_cpu_ms_per_step"].items())
    costs = ", ".join(f"{m} {v:+}%" for m, v in rerun["cpu_cost_vs_off_pct"].items())
    print(f"Server CPU ms per step (medians, all its threads): {cells}; extra vs off: {costs}")


def write_json(path: pathlib.Path | None, results: dict[str, Any]) -> None:
    """The results as JSON at `path`, when one is given (every bench's --json-out)."""
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(results, indent=2) + "\n")


def print_table(results: dict[str, Any]) -> None:
    where = f"in {results['actor_processes']} processes" if results.get("actor_processes") else "as threads"
    print(f"\n## vlc-server ({results['model']}, {results['threads']} torch thread(s), "
          f"--batch-delay-ms {results['batch_delay_ms']}, actors {where}; medians)")  # fmt: skip
    print("| actors | bus p50 / p99 ms | floor p50 / p99 ms | bus steps/s: closed loop / pipelined | floor steps/s "
          "| re-encode steps/s: per actor / batched | bus (closed / pipelined) vs the faster re-encode |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for r in results["rows"]:
        base = max(r["reencode_steps_per_s"], r["reencode_batched_steps_per_s"])
        print(
            f"| {r['actors']} | {r['bus_p50_ms']} / {r['bus_p99_ms']} | {r['floor_p50_ms']} / {r['floor_p99_ms']} "
            f"| {r['bus_steps_per_s']} / {r['bus_pipelined_steps_per_s']} | {r['floor_steps_per_s']} "
            f"| {r['reencode_steps_per_s']} / {r['reencode_batched_steps_per_s']} "
            f"| {r['bus_steps_per_s'] / base:.1f}x / {r['bus_pipelined_steps_per_s'] / base:.1f}x |"
        )
    one = results["rows"][0]
    print(f"bus p50 at 1 actor vs goal 1.3 x floor + 1 ms: {one['bus_p50_ms']} vs "
          f"{1.3 * one['floor_p50_ms'] + 1:.2f} ms")  # fmt: skip
    lat = results["latency_by_step"]
    print(f"latency p50, steps 5-15 vs the last steps of a {lat['steps']}-step episode: "
          f"{lat['p50_ms_steps_5_15']} vs {lat['p50_ms_last_steps']} ms")  # fmt: skip
    mem = results["memory"]
    print(f"{mem['episodes']} live episodes of {mem['steps_each']} steps: cached state {mem['state_kb_per_episode']} KB "
          f"per episode (features: {mem['feature_kb_per_step']} KB per step, buffers grown by doubling); "
          f"server RSS {mem['rss_base_mb']} -> {mem['rss_open_mb']} MB, {mem['rss_kb_per_episode']} KB per episode")  # fmt: skip
