"""The HTTP peer of `vlc-bench serve`: the reward server most people would write instead.

OpenRLHF's `serve_rm` is the pattern: a FastAPI app behind uvicorn, one POST per request,
batching only within a request. Here each actor POSTs its current window (the model's
max_frames frames, window(t) of its episode, as raw uint8 bytes, not base64 JSON, so the
peer is not slowed by an encoding we chose for it) and the server runs the whole window
through the same critic (the re-encode scheme; the tower runs as the bench's server runs it,
--graph) and answers the score at the window's last position, the number the bus gives for
step t. Same checkpoint, same machine,
same torch threads, one uvicorn worker. OpenRLHF calls its model inside the async handler,
which serialises requests; this peer hands the model call to the thread pool instead, so
requests of different actors overlap on the cores (the stronger baseline).

    python -m vlc_trainer.bench.serve_http --checkpoint models/vlc-mw50 --port 8777   # the server
"""

# No `from __future__ import annotations`: FastAPI reads the endpoint's annotations at run time.

import argparse
import http.client
import json
import statistics
import subprocess
import sys
import time
from typing import Any

import numpy as np

from vlc_client.signals import stop_processes
from vlc_trainer.bench.serve_actors import CAPTION, in_threads


def build_app(checkpoint_dir: str, graph: str = "eager"):
    """The FastAPI app: POST /score (raw uint8 window, ?caption=), GET /health; the tower runs as `graph`."""
    import torch
    from fastapi import FastAPI, HTTPException, Request, Response
    from starlette.concurrency import run_in_threadpool

    from vlc_service import checkpoint
    from vlc_service.settings import Inference
    from vlc_service.streaming import LoadedModel
    from vlc_trainer.bench.serve_baselines import window_scores

    critic, config = checkpoint.load(checkpoint_dir)
    model = LoadedModel(critic, config.version, config, inference=Inference(graph=graph))
    model.warm_up()
    size, frames = model.frame_size, critic.config.max_frames
    shape = (1, frames, size, size, 3)
    app = FastAPI()

    @app.get("/health")
    def health() -> dict[str, Any]:
        return {"frames": frames, "size": size}

    @app.post("/score")
    async def score(request: Request, caption: str) -> Response:
        body = await request.body()
        if len(body) != int(np.prod(shape)):
            raise HTTPException(400, f"expected {np.prod(shape)} bytes: {frames} frames of {size}x{size} rgb8")
        video = torch.frombuffer(bytearray(body), dtype=torch.uint8).view(shape)  # (1, F, S, S, 3)
        value = await run_in_threadpool(window_score, video, caption)  # off the event loop: requests overlap
        return Response(f'{{"score": {value}}}', media_type="application/json")

    def window_score(video: torch.Tensor, caption: str) -> float:
        return float(window_scores(model, video, [caption])[0])  # S at the window's last position

    return app


def serve(checkpoint_dir: str, port: int, threads: int, graph: str = "eager") -> None:
    import torch
    import uvicorn

    torch.set_num_threads(threads)
    uvicorn.run(build_app(checkpoint_dir, graph), host="127.0.0.1", port=port, log_level="warning", access_log=False)


class HTTPPeer:
    """A peer server as a subprocess (`module`: this one, or serve_ray), up once GET /health is 200."""

    def __init__(self, checkpoint_dir: str, port: int, threads: int, timeout: float = 180.0,
                 module: str = "vlc_trainer.bench.serve_http", graph: str = "eager") -> None:  # fmt: skip
        argv = [sys.executable, "-m", module, "--checkpoint", checkpoint_dir,
                "--port", str(port), "--threads", str(threads), "--graph", graph]  # fmt: skip
        self.port = port
        self.process = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + timeout
        while True:
            if self.process.poll() is not None:
                raise RuntimeError(
                    f"the HTTP peer exited ({self.process.returncode}): {self.process.stderr.read()[-2000:]}"
                )
            try:
                connection = http.client.HTTPConnection("127.0.0.1", port, timeout=2)
                connection.request("GET", "/health")
                response = connection.getresponse()
                response.read()
                connection.close()
                if response.status == 200:
                    return
                raise ConnectionError(f"/health answered {response.status}")  # routes not up yet
            except OSError:
                if time.monotonic() > deadline:
                    self.close()
                    raise RuntimeError(f"the HTTP peer did not answer on port {port} within {timeout:g} s") from None
                time.sleep(0.2)

    def close(self) -> None:
        stop_processes([self.process], timeout=20)


class HTTPActor:
    """A closed-loop actor of the peer: keeps its episode's frames, POSTs window(t) each step."""

    def __init__(self, port: int, frames_per_window: int) -> None:
        self.connection = http.client.HTTPConnection("127.0.0.1", port, timeout=60)  # keep-alive
        self.frames_per_window = frames_per_window
        self.scores: list[float] = []  # of the last episode, step by step

    def score(self, window_frames: np.ndarray) -> float:
        self.connection.request("POST", f"/score?caption={CAPTION.replace(' ', '%20')}",
                                body=np.ascontiguousarray(window_frames).tobytes(),
                                headers={"Content-Type": "application/octet-stream"})  # fmt: skip
        response = self.connection.getresponse()
        body = response.read()
        if response.status != 200:
            raise RuntimeError(f"HTTP peer answered {response.status}: {body[:300]!r}")
        return float(json.loads(body)["score"])

    def episode(self, frames: np.ndarray, steps: int) -> list[float]:
        """Latency (s) of each step, the window of frames 0..t re-sent every step."""
        from vlc_service.model.scoring import window_of

        latencies, self.scores = [], []
        for t in range(steps):
            indices = [i % len(frames) for i in window_of(t, self.frames_per_window)]
            start = time.perf_counter()
            self.scores.append(self.score(frames[indices]))
            latencies.append(time.perf_counter() - start)
        return latencies

    def close(self) -> None:
        self.connection.close()


def run_http_actors(port: int, frames_per_window: int, frames: np.ndarray, n: int, steps: int,
                    depth: int = 1) -> tuple[list[float], float]:  # fmt: skip
    """n actors at once, each with `depth` connections in flight (1: closed loop): latencies, steps/s.

    HTTP/1.1 answers one request per connection at a time, so an actor that keeps `depth`
    steps in flight (as --pipeline does on the bus) needs `depth` connections, each taking
    every depth-th step.
    """

    def lane() -> list[float]:
        actor = HTTPActor(port, frames_per_window)
        try:
            return actor.episode(frames, steps // depth)
        finally:
            actor.close()

    results, wall = in_threads([lane for _ in range(n * depth)])
    latencies = [lat for lane_latencies in results for lat in lane_latencies]
    return latencies, len(latencies) / wall


def http_rows(peer: HTTPPeer, frames_per_window: int, frames: np.ndarray, actor_counts, steps: int,
              repeats: int, pipeline: int, name: str = "http") -> list[dict[str, Any]]:  # fmt: skip
    """Per actor count: closed-loop p50/p99 and steps/s, and pipelined steps/s (medians of repeats)."""
    from vlc_trainer.bench.serve_phases import pct

    run_http_actors(peer.port, frames_per_window, frames, 1, 10)  # warm-up
    rows = []
    for n in actor_counts:
        closed, piped = [], []
        for _ in range(repeats):
            lat, rate = run_http_actors(peer.port, frames_per_window, frames, n, steps)
            closed.append((pct(lat, 50), pct(lat, 99), rate))
            piped.append(run_http_actors(peer.port, frames_per_window, frames, n, steps, depth=pipeline)[1])
        p50, p99, rate = (round(statistics.median(r[k] for r in closed), 2) for k in range(3))
        rows.append({"actors": n, f"{name}_p50_ms": p50, f"{name}_p99_ms": p99, f"{name}_steps_per_s": rate,
                     f"{name}_pipelined_steps_per_s": round(statistics.median(piped), 2)})  # fmt: skip
    return rows


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="The HTTP reward-server peer of vlc-bench serve.")
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument("--port", type=int, required=True)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--graph", choices=("eager", "trace", "compile"), default="eager")
    options = parser.parse_args()
    serve(options.checkpoint, options.port, options.threads, options.graph)
