"""vlc-bench: the project's benchmarks. Each prints a markdown table for BENCHMARKS.md.

vlc-bench datagen           data-generation throughput, 1 vs 2 workers, MW50 projection
vlc-bench train             training throughput (clips/s) per image encoder and torch thread count
vlc-bench tower             per-frame cost of each image tower (EfficientNet-Lite, CLIP ViT on random weights), per-caption text cost
vlc-bench serve             vlc-server latency and steps/s vs the model in-process
vlc-bench actor             actor env steps/s: sparse, vlc blocking, vlc pipelined
vlc-bench sac               one SAC update's cost: plain vs fused, float32 vs bf16, 1 vs 2 threads
vlc-bench rl                SAC success rates: VLC + sparse vs sparse vs dense (hours; not CI)
vlc-bench rl-speed          env steps/s of VLC + sparse runs (one, two at once), old settings vs new; each step's profile
vlc-bench probe             the critic on the rl runs' own policies' episodes: which link fails
vlc-bench optimize          search plans against the served critic: does its optimum do the task? (exploit ratio)
vlc-bench soak              many actor processes x many steps: answers lost, duplicated, out of order; memory
vlc-bench help              seconds for every command's --help and a bad argument
"""

from __future__ import annotations

from typing import Any

from vlc_client.entrypoint import deferred
from vlc_trainer import entrypoint
from vlc_trainer.bench.optimize_options import OptimizeBench
from vlc_trainer.bench.options import (
    ActorBench,
    DatagenBench,
    HelpBench,
    ProbeBench,
    RLBench,
    RLSpeedBench,
    SACBench,
    ServeBench,
    SoakBench,
    TowerBench,
    TrainBench,
)

# Each bench's code (torch, the simulator) loads when it runs: --help is fast.

BENCHES = {
    "datagen": (DatagenBench, deferred("vlc_trainer.bench.datagen:run")),
    "train": (TrainBench, deferred("vlc_trainer.bench.train:run")),
    "tower": (TowerBench, deferred("vlc_trainer.bench.tower:run")),
    "serve": (ServeBench, deferred("vlc_trainer.bench.serve:run")),
    "actor": (ActorBench, deferred("vlc_trainer.bench.actor:run")),
    "sac": (SACBench, deferred("vlc_trainer.bench.sac:run")),
    "rl": (RLBench, deferred("vlc_trainer.bench.rl:run")),
    "rl-speed": (RLSpeedBench, deferred("vlc_trainer.bench.rl_speed:run")),
    "probe": (ProbeBench, deferred("vlc_trainer.bench.probe:run")),
    "optimize": (OptimizeBench, deferred("vlc_trainer.bench.optimize:run")),
    "soak": (SoakBench, deferred("vlc_trainer.bench.soak:run")),
    "help": (HelpBench, deferred("vlc_trainer.bench.help:run")),
}


def main(config: Any) -> None:
    """Run the bench whose config `config` is."""
    for cls, run in BENCHES.values():
        if isinstance(config, cls):
            run(config)


def cli() -> None:
    # stop_on_sigterm: a bench stopped by `kill` still stops its servers and actors
    entrypoint.run("vlc-bench", {name: cls for name, (cls, _) in BENCHES.items()}, main, __doc__, stop_on_sigterm=True)


if __name__ == "__main__":
    cli()
