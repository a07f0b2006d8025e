"""The Ray Serve peer of `vlc-bench serve`: HTTP with cross-request batching.

The same request as the HTTP peer (serve_http.py: POST /score?caption=..., the raw uint8
window), served by a Ray Serve deployment whose `@serve.batch` gathers up to --max-batch
requests of different actors, waiting at most --batch-wait-ms, into one critic call: what a
user gets from Ray Serve's documented batching. Ray is not in the project's lock (about 40
packages); the trainer's `peers` extra (`pip install -e "./trainer[peers]"`) brings it for `--peers ray`.

    python -m vlc_trainer.bench.serve_ray --checkpoint models/vlc-mw50 --port 8778
"""

from __future__ import annotations

import argparse
import signal
import threading


def serve_forever(checkpoint_dir: str, port: int, threads: int, max_batch: int, batch_wait_ms: float,
                  graph: str = "eager") -> None:  # fmt: skip
    import ray
    import torch
    from ray import serve
    from starlette.requests import Request
    from starlette.responses import JSONResponse

    @serve.deployment(max_ongoing_requests=256)
    class Critic:
        def __init__(self) -> None:
            from vlc_service import checkpoint
            from vlc_service.settings import Inference
            from vlc_service.streaming import LoadedModel

            torch.set_num_threads(threads)
            critic, saved = checkpoint.load(checkpoint_dir)
            self.model = LoadedModel(critic, saved.version, saved, inference=Inference(graph=graph))
            size = self.model.frame_size
            self.shape = (critic.config.max_frames, size, size, 3)

        @serve.batch(max_batch_size=max_batch, batch_wait_timeout_s=batch_wait_ms / 1000)
        async def scores(self, items: list[tuple[bytes, str]]) -> list[float]:
            from vlc_trainer.bench.serve_baselines import window_scores

            videos = torch.stack([torch.frombuffer(bytearray(b), dtype=torch.uint8).view(self.shape) for b, _ in items])
            return window_scores(self.model, videos, [c for _, c in items]).tolist()  # (B,): S at each window's end

        async def __call__(self, request: Request) -> JSONResponse:
            body = await request.body()
            return JSONResponse({"score": await self.scores((body, request.query_params["caption"]))})

    @serve.deployment
    class Health:
        async def __call__(self, request: Request) -> dict:
            return {"ok": True}

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    serve.start(http_options={"host": "127.0.0.1", "port": port})
    serve.run(Critic.bind(), name="critic", route_prefix="/score")
    serve.run(Health.bind(), name="health", route_prefix="/health")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    stop.wait()
    serve.shutdown()
    ray.shutdown()


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="The Ray Serve peer of vlc-bench serve.")
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument("--port", type=int, required=True)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--max-batch", type=int, default=16)
    parser.add_argument("--batch-wait-ms", type=float, default=2.0)
    parser.add_argument("--graph", choices=("eager", "trace", "compile"), default="eager")
    options = parser.parse_args()
    serve_forever(options.checkpoint, options.port, options.threads, options.max_batch, options.batch_wait_ms,
                  options.graph)  # fmt: skip
