"""What handing episodes to the closed loop costs the server: CPU per step and bytes per episode.

    .venv/bin/python scripts/episode_cost.py models/vlc-mw50 --steps 200 --repeats 3

Streams one episode of random frames of the checkpoint's size through a `StreamingScorer`,
one step per call as a lone actor's steps arrive, with and without `keep_episodes` (what
`vlc-server --publish-episodes` turns on), alternating, and prints the median milliseconds
per step of each, the extra, and the size and encoding time of the episode's EpisodeFeatures
message. One torch thread, as the server runs beside the actors.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import torch

from vlc_service import checkpoint
from vlc_service.episodes import encode_episode
from vlc_service.streaming import LoadedModel, StepInput, StreamingScorer


def stream(model: LoadedModel, frames: np.ndarray, keep: bool, name: str) -> tuple[float, StreamingScorer]:
    """Seconds per step of one episode streamed step by step."""
    scorer = StreamingScorer(model, keep_episodes=keep)
    started = time.perf_counter()
    for t, frame in enumerate(frames):
        scorer.process([StepInput("a0", name, t, "Close a door with a revolving joint", frame, last=t == len(frames) - 1,
                                  success=False)])  # fmt: skip
    return (time.perf_counter() - started) / len(frames), scorer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("--steps", type=int, default=200, help="steps of the episode (vlc-bench rl: 200)")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    critic, config = checkpoint.load(args.checkpoint)
    model = LoadedModel(critic, config["version"], config)
    size = model.image_size
    frames = np.random.default_rng(0).integers(0, 256, (args.steps, size, size, 3), dtype=np.uint8)
    model.warm_up()
    stream(model, frames[:20], True, "warm")
    plain, kept = [], []
    for r in range(args.repeats):
        plain.append(stream(model, frames, False, f"p{r}")[0])
        seconds, scorer = stream(model, frames, True, f"k{r}")
        kept.append(seconds)
    episode = scorer.finished[0]
    started = time.perf_counter()
    payload = encode_episode(episode)
    encode_ms = 1e3 * (time.perf_counter() - started)
    result = {"steps": args.steps, "ms_per_step_plain": round(1e3 * statistics.median(plain), 3),
              "ms_per_step_keeping": round(1e3 * statistics.median(kept), 3),
              "extra_ms_per_step": round(1e3 * (statistics.median(kept) - statistics.median(plain)), 3),
              "episode_bytes": len(payload), "bytes_per_step": round(len(payload) / args.steps),
              "encode_ms": round(encode_ms, 2), "repeats": args.repeats}  # fmt: skip
    print(json.dumps(result))


if __name__ == "__main__":
    main()
