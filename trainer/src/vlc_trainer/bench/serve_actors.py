"""The simulated actors of `vlc-bench serve`: closed-loop `RewardClient`s, as threads of the
bench or spread over worker processes of their own.

Frames are random uint8 at the model's size: the critic's cost does not depend on content.
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable

import numpy as np
import zenoh

from vlc_client.bus import BusConfig, open_session
from vlc_client.reward_client import RewardClient
from vlc_client.tasks import caption_of

NS = "bench"
"""The bus namespace of the bench's servers and actors."""
CAPTION = caption_of("drawer-open-v3")
"""A training caption: the shipped checkpoints' caption tables hold its embedding, so no server
loads MiniLM for it (a GPU machine without the MiniLM wheel runs the bench too)."""


def random_frames(size: int, count: int = 64) -> np.ndarray:
    """What every simulated actor shows the critic, the same in every process (seed 0)."""
    return np.random.default_rng(0).integers(0, 256, (count, size, size, 3), dtype=np.uint8)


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

    def job(i: int) -> Callable[[], list[float]]:
        if depth:
            return lambda: actors[i].pipelined(f"{tag}-{i}", frames, steps, depth) or []
        return lambda: actors[i].episode(f"{tag}-{i}", frames, steps)

    results, wall = in_threads([job(i) for i in range(len(actors))])
    return [x for r in results for x in r], len(actors) * steps / wall


def in_threads(jobs: list[Callable[[], list[float]]]) -> tuple[list[list[float]], float]:
    """Every job at once, a thread each: what each returned, and the wall time of them all.

    The first error of any job is raised after all have ended.
    """
    results: list[list[float]] = [[] for _ in jobs]
    errors: list[BaseException] = []

    def go(i: int) -> None:
        try:
            results[i] = jobs[i]()
        except BaseException as err:  # surfaced below, after the join
            errors.append(err)

    threads = [threading.Thread(target=go, args=(i,)) for i in range(len(jobs))]
    start = time.perf_counter()
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    wall = time.perf_counter() - start
    if errors:
        raise errors[0]
    return results, wall


class ActorProcesses:
    """Simulated actors spread over worker processes (actor i in worker i mod P), so that their
    Python does not share one interpreter lock: closer to real actors, one process each."""

    def __init__(self, endpoint: str, count: int, processes: int, size: int) -> None:
        import multiprocessing

        context = multiprocessing.get_context("spawn")  # Zenoh: never fork after a session opened
        self.results = context.Queue()
        self.commands = [context.Queue() for _ in range(processes)]
        self.workers = [
            context.Process(target=_actor_worker, args=(endpoint, list(range(w, count, processes)), size,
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


def _actor_worker(endpoint: str, ids: list[int], size: int, commands, results) -> None:
    session = open_session(BusConfig(connect=(endpoint,)))
    actors = [(i, SimActor(session, f"sim-{i}")) for i in ids]
    frames = random_frames(size)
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
