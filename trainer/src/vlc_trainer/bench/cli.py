"""vlc-bench: the project's benchmarks. Each prints a markdown table for BENCHMARKS.md.

vlc-bench datagen           data-generation throughput, 1 vs 2 workers, MW50 projection
vlc-bench train             training throughput (clips/s) per image encoder and torch thread count
vlc-bench serve             vlc-server latency and steps/s vs the model in-process
vlc-bench actor             actor env steps/s: sparse, vlc blocking, vlc pipelined
vlc-bench sac               one SAC update's cost: plain vs fused, float32 vs bf16, 1 vs 2 threads
vlc-bench rl                SAC success rates: VLC + sparse vs sparse vs dense (hours; not CI)
vlc-bench probe             the critic on the rl runs' own policies' episodes: which link fails
vlc-bench soak              many actor processes x many steps: answers lost, duplicated, out of order; memory
"""

from __future__ import annotations

from typing import Any

from vlc_trainer import entrypoint
from vlc_trainer.bench.actor import ActorBench
from vlc_trainer.bench.actor import run as run_actor
from vlc_trainer.bench.datagen import DatagenBench
from vlc_trainer.bench.datagen import run as run_datagen
from vlc_trainer.bench.probe import ProbeBench
from vlc_trainer.bench.probe import run as run_probe
from vlc_trainer.bench.rl import RLBench
from vlc_trainer.bench.rl import run as run_rl
from vlc_trainer.bench.sac import SACBench
from vlc_trainer.bench.sac import run as run_sac
from vlc_trainer.bench.serve import ServeBench
from vlc_trainer.bench.serve import run as run_serve
from vlc_trainer.bench.soak import SoakBench
from vlc_trainer.bench.soak import run as run_soak
from vlc_trainer.bench.train import TrainBench
from vlc_trainer.bench.train import run as run_train

BENCHES = {
    "datagen": (DatagenBench, run_datagen),
    "train": (TrainBench, run_train),
    "serve": (ServeBench, run_serve),
    "actor": (ActorBench, run_actor),
    "sac": (SACBench, run_sac),
    "rl": (RLBench, run_rl),
    "probe": (ProbeBench, run_probe),
    "soak": (SoakBench, run_soak),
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
