"""`vlc-bench train`: training throughput (clips/s) of the critic on this machine.

Times full optimizer steps (frame encoder, pairwise transformer, VLC loss, AdamW) on random
uint8 clips, so no dataset is needed; the median over repeats for each thread count.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from typing import Any

import torch

from vlc_service.model import Critic, ModelConfig
from vlc_trainer.losses import vlc_loss


@dataclasses.dataclass(frozen=True)
class TrainBench:
    """Measure training clips/s with the default CPU model."""

    captions_per_batch: int = 16
    """Captions (= matched successes) per batch."""
    failures_per_batch: int = 16
    """Failure clips per batch."""
    threads: tuple[int, ...] = (1, 2)
    """Torch thread counts to compare."""
    steps: int = 10
    """Timed steps per repeat (after 2 warm-up steps)."""
    repeats: int = 3
    """Repeats (the median is reported)."""


def run(bench: TrainBench) -> dict[str, Any]:
    from vlc_trainer.train import PairScorer  # here: its torchvision import costs every vlc-bench seconds

    torch.manual_seed(0)
    critic = Critic(ModelConfig()).train()
    scorer = PairScorer(critic)
    optimizer = torch.optim.AdamW(critic.parameters(), lr=1e-4)
    clips = bench.captions_per_batch + bench.failures_per_batch
    videos, captions = critic.fake_batch(clips)
    captions = captions[: bench.captions_per_batch]

    def step() -> None:
        pair_scores, scale = scorer(videos, captions)
        loss = vlc_loss(pair_scores, scale)["loss"]
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    results = {"params": sum(p.numel() for p in critic.parameters()), "clips_per_batch": clips, "rows": []}
    for threads in bench.threads:
        torch.set_num_threads(threads)
        for _ in range(2):
            step()
        rates = []
        for _ in range(bench.repeats):
            start = time.perf_counter()
            for _ in range(bench.steps):
                step()
            rates.append(bench.steps * clips / (time.perf_counter() - start))
        results["rows"].append({"threads": threads, "clips_per_s": round(statistics.median(rates), 1)})
    print(f"\n## training throughput ({results['params']:,} parameters, {clips} clips of 12 frames per step)")
    print("| torch threads | clips/s | steps/s |")
    print("|---|---|---|")
    for row in results["rows"]:
        print(f"| {row['threads']} | {row['clips_per_s']} | {row['clips_per_s'] / clips:.2f} |")
    return results
