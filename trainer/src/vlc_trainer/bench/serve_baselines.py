"""What `vlc-bench serve` compares the bus against: the model called in this process.

- the floor: the streaming scorer, one new frame per step and per actor (cached features; all
  actors' steps in one batch, as the server batches), the least a reward can cost;
- re-encode: the official code's way, the whole window through the model at every step.

Both run the model as the bench's server does (`LoadedModel`: the same tower graph, autocast
and device), so that a faster tower speeds the baselines as much as the bus.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from vlc_service.model.critic import window
from vlc_service.streaming import LoadedModel, StepInput, StreamingScorer
from vlc_trainer.bench.serve_actors import CAPTION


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


def window_scores(model: LoadedModel, videos: torch.Tensor, captions: list[str]) -> torch.Tensor:
    """The re-encode scheme's step: whole windows uint8 (B, F, H, W, 3) through the model, as the
    model runs on the server (the same tower graph, autocast and device) -> S at each window's end (B,)."""
    B, F = videos.shape[:2]  # windows, frames per window
    feats = model.encode_frames(videos.flatten(0, 1)).view(B, F, -1)  # (B, F, width): F tower passes per window
    return model.score_windows(model.caption_tokens(captions), feats)  # (B,)


def re_encode(model: LoadedModel, frames: np.ndarray, actors: int, steps: int, batched: bool) -> float:
    """The official way: the whole 12-frame window through the model at every step; steps/s."""
    start = time.perf_counter()
    for t in range(steps):
        clip = torch.from_numpy(frames[[i % len(frames) for i in window(t, model.frames)]])  # (F, H, W, 3)
        if batched:
            window_scores(model, clip.unsqueeze(0).expand(actors, *clip.shape), [CAPTION] * actors)  # (actors,)
        else:
            for _ in range(actors):
                window_scores(model, clip.unsqueeze(0), [CAPTION])  # (1,)
    if model.device.type == "cuda":
        torch.cuda.synchronize()
    return actors * steps / (time.perf_counter() - start)
