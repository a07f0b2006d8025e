"""What `vlc-bench serve` compares the bus against: the model called in this process.

- the floor: the streaming scorer, one new frame per step and per actor (cached features; all
  actors' steps in one batch, as the server batches), the least a reward can cost;
- re-encode: the official code's way, the whole window through the model at every step.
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
