"""GFLOP/s of one SAC-sized matmul on this CPU: torch float32 and bfloat16, numpy float32.

    .venv/bin/python scripts/matmul_rate.py                 # (256 x 400) @ (400 x 400), one thread
    .venv/bin/python scripts/matmul_rate.py --rows 64 --size 128 --repeats 20

SAC's update (batch 256, 3 x 400 units) is mostly matmuls of this shape, so their rate says
what the update can cost here (BENCHMARKS.md, "One SAC update"). bfloat16 is fast only with
bf16 units (amx_bf16, avx512_bf16 in lscpu); elsewhere torch emulates it.
"""

from __future__ import annotations

import argparse
import json
import time

import torch


def seconds_per_call(fn, repeats: int) -> float:
    for _ in range(min(10, repeats)):
        fn()
    started = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - started) / repeats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=256, help="rows of the left matrix (SAC's batch)")
    parser.add_argument("--size", type=int, default=400, help="inner and output size (SAC's hidden width)")
    parser.add_argument("--repeats", type=int, default=200, help="timed calls per variant (bf16: a tenth)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    a, w = torch.randn(args.rows, args.size), torch.randn(args.size, args.size)
    flop = 2 * args.rows * args.size * args.size
    a16, w16 = a.bfloat16(), w.bfloat16()
    an, wn = a.numpy(), w.numpy()
    rows = {
        "torch float32": seconds_per_call(lambda: a @ w, args.repeats),
        "torch bfloat16": seconds_per_call(lambda: a16 @ w16, max(1, args.repeats // 10)),
        "numpy float32": seconds_per_call(lambda: an @ wn, args.repeats),
    }
    print(f"| ({args.rows} x {args.size}) @ ({args.size} x {args.size}), {args.threads} thread(s) | ms | GFLOP/s |")
    print("|---|---|---|")
    for name, seconds in rows.items():
        print(f"| {name} | {1e3 * seconds:.3f} | {flop / seconds / 1e9:.1f} |")
    print(json.dumps({name: round(flop / s / 1e9, 2) for name, s in rows.items()}))


if __name__ == "__main__":
    main()
