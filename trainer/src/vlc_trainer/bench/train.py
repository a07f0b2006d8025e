"""`vlc-bench train`: training throughput (clips/s) of the critic on this machine (or a GPU: --device).

Times vlc-train's own optimizer step (`train.train_step`: frame encoder, pairwise transformer,
VLC loss, AdamW over its parameter groups at its schedule) on random uint8 clips, so no dataset is needed; the median over repeats for each thread count. For a
pretrained tower the step is what vlc-train runs: the temporal model on cached frozen features
(random float16 of the cache's shape), so the tower's own cost is not in it (it is paid once
per dataset, by `vlc-features`); `tower_frames_per_s` is that once-per-frame cost, measured in
the same run.
"""

from __future__ import annotations

import pathlib
import statistics
import time
import types
from typing import Any

import torch

from vlc_client.render_spec import RenderSpec
from vlc_service.devices import torch_device
from vlc_service.model import Critic, ModelConfig
from vlc_trainer.bench.options import TrainBench
from vlc_trainer.bench.results import write_json


def run(bench: TrainBench) -> dict[str, Any]:
    clips = bench.captions_per_batch + bench.failures_per_batch
    rows = [row for encoder in bench.encoders for row in measure(encoder, bench)]
    results = {"clips_per_batch": clips, "device": bench.device, "text_encoder": bench.text_encoder, "rows": rows}
    print(f"\n## training throughput ({clips} clips of 12 frames per step)")
    print(
        "| image encoder | trained parameters | torch threads | clips/s | steps/s | tower frames/s (once per dataset) |"
    )
    print("|---|---|---|---|---|---|")
    for row in rows:
        print(f"| {row['encoder']} | {row['trained_params']:,} | {row['threads']} | {row['clips_per_s']} | "
              f"{row['clips_per_s'] / clips:.2f} | {row.get('tower_frames_per_s', '')} |")  # fmt: skip
    write_json(bench.json_out, results)
    return results


def measure(encoder: str, bench: TrainBench) -> list[dict[str, Any]]:
    """Median clips/s of full training steps with one image encoder, per thread count."""
    # here: their torchvision import costs every vlc-bench seconds
    from vlc_trainer.train import PairScorer, optimizer_for, train_step
    from vlc_trainer.train_cli import Args as TrainArgs

    torch.manual_seed(0)
    clips = bench.captions_per_batch + bench.failures_per_batch
    device = torch_device(bench.device)
    critic = Critic(ModelConfig(image_encoder=encoder, text_encoder=bench.text_encoder)).to(device).train()
    # vlc-train's own step, optimizer and schedule at its defaults, on this bench's batch
    recipe = TrainArgs(data=(), out=pathlib.Path("."), captions_per_batch=bench.captions_per_batch,
                       failures_per_batch=bench.failures_per_batch, progress=False)  # fmt: skip
    scorer, optimizer = PairScorer(critic), optimizer_for(critic, recipe.lr, recipe.weight_decay)
    videos, captions = critic.fake_batch(clips, size=RenderSpec().width)  # (clips, 12, 96, 96, 3) uint8
    captions = captions[: bench.captions_per_batch]
    inputs = videos.numpy()  # (clips, 12, 96, 96, 3): what the batch sampler hands vlc-train
    if critic.tower is not None:  # what vlc-train feeds it: the cached frozen features
        with torch.no_grad():
            features = critic.encode_frozen(videos.to(device).flatten(0, 1))  # (clips * 12, D)
        inputs = features.half().view(clips, videos.shape[1], -1).cpu().numpy()  # (clips, 12, D) float16
    batch = types.SimpleNamespace(videos=inputs, captions=captions)
    done = 0

    def step() -> None:
        nonlocal done
        train_step(scorer, optimizer, batch, done, recipe, device)
        done += 1

    def timed(work) -> float:
        """Seconds of `work()`, with the GPU's queue drained before and after."""
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        start = time.perf_counter()
        work()
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        return time.perf_counter() - start

    def steps() -> None:
        for _ in range(bench.steps):
            step()

    def tower_pass() -> None:
        with torch.no_grad():
            critic.encode_frozen(videos[:4].to(device).flatten(0, 1))  # (48, D): 48 frames

    rows = []
    for threads in bench.threads:
        torch.set_num_threads(threads)
        for _ in range(2):
            step()
        rates, tower = [], []
        for _ in range(bench.repeats):
            rates.append(bench.steps * clips / timed(steps))
            if critic.tower is not None:
                tower.append(48 / timed(tower_pass))
        row = {"encoder": encoder, "threads": threads, "trained_params": sum(p.numel() for p in critic.parameters()),
               "clips_per_s": round(statistics.median(rates), 1)}  # fmt: skip
        if tower:
            row["tower_frames_per_s"] = round(statistics.median(tower), 1)
        rows.append(row)
    return rows
