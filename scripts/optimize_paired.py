"""Two searches of `vlc-bench optimize` pair by pair: does objective A's optimum succeed where B's does not?

    .venv/bin/python scripts/optimize_paired.py runs/optimize cascade-t10x5:critic+sparse sparse-t10x5:sparse

Reads OUT/NAME/pairs.jsonl of both runs and keeps the (task, scene) pairs both searched whose dense
optimum succeeds in both (the same seed gives the same dense search, so both runs agree on which).
At each budget both read: how many pairs each optimum succeeds on, on how many only one does, and
the paired difference of the two success shares with a 95% bootstrap interval (pairs resampled);
then the same per task at the largest budget. The critic + sparse and sparse searches start from
the same plans, so A only counts successes the critic led the search to and sparse alone missed.
"""

from __future__ import annotations

import argparse
import json
import pathlib

import numpy as np


def load(runs: pathlib.Path, name: str) -> dict[tuple[str, int], dict]:
    path = runs / name / "pairs.jsonl"
    if not path.exists():
        raise SystemExit(f"{path} does not exist: run vlc-bench optimize --name {name} --out {runs} first")
    pairs = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return {(p["task"], p["scene_number"]): p for p in pairs}


def succeeded(pair: dict, budget: str, objective: str) -> bool | None:
    row = pair["budgets"].get(budget, {})
    return None if objective not in row else bool(row[objective]["success"])


def paired_interval(a: np.ndarray, b: np.ndarray, rng: np.random.Generator, draws: int = 10_000) -> tuple[float, float]:
    """95% bootstrap interval of mean(a) - mean(b), the pairs resampled together."""
    picks = rng.integers(0, len(a), size=(draws, len(a)))  # (draws, pairs)
    differences = a[picks].mean(1) - b[picks].mean(1)  # (draws,)
    return float(np.quantile(differences, 0.025)), float(np.quantile(differences, 0.975))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=pathlib.Path, help="vlc-bench optimize's --out")
    parser.add_argument("a", help="NAME:OBJECTIVE, e.g. cascade-t10x5:critic+sparse")
    parser.add_argument("b", help="NAME:OBJECTIVE, e.g. sparse-t10x5:sparse")
    args = parser.parse_args()
    (name_a, obj_a), (name_b, obj_b) = (spec.split(":", 1) for spec in (args.a, args.b))
    runs_a, runs_b = load(args.runs, name_a), load(args.runs, name_b)
    common = sorted(set(runs_a) & set(runs_b))
    budgets = sorted(set.intersection(*(set(p["budgets"]) for p in [*runs_a.values(), *runs_b.values()])), key=int)
    rng = np.random.default_rng(0)
    print(f"| plans | pairs (dense succeeds in both) | {args.a} succeeds | {args.b} succeeds | both | only A | only B "
          "| A - B, 95% interval |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    per_budget = {}
    for budget in budgets:
        rows = []
        for key in common:
            pa, pb = runs_a[key], runs_b[key]
            if not (succeeded(pa, budget, "dense") and succeeded(pb, budget, "dense")):
                continue
            sa, sb = succeeded(pa, budget, obj_a), succeeded(pb, budget, obj_b)
            if sa is not None and sb is not None:
                rows.append((key[0], sa, sb))
        if not rows:
            continue
        a = np.array([r[1] for r in rows], float)  # (pairs,)
        b = np.array([r[2] for r in rows], float)  # (pairs,)
        low, high = paired_interval(a, b, rng)
        print(f"| {budget} | {len(rows)} | {a.mean():.0%} ({int(a.sum())}) | {b.mean():.0%} ({int(b.sum())}) | "
              f"{int((a * b).sum())} | {int((a * (1 - b)).sum())} | {int(((1 - a) * b).sum())} | "
              f"{a.mean() - b.mean():+.0%} [{low:+.0%}, {high:+.0%}] |")  # fmt: skip
        per_budget[budget] = rows
    if not per_budget:
        raise SystemExit(f"no pair of {name_a} and {name_b} has both objectives and a successful dense optimum")
    budget = budgets[-1]
    print(f"\n| task, {budget} plans | pairs | A succeeds | B succeeds | only A | only B |")
    print("|---|---|---|---|---|---|")
    for task in sorted({r[0] for r in per_budget[budget]}):
        mine = [(sa, sb) for t, sa, sb in per_budget[budget] if t == task]
        print(f"| {task} | {len(mine)} | {sum(sa for sa, _ in mine)} | {sum(sb for _, sb in mine)} | "
              f"{sum(sa and not sb for sa, sb in mine)} | {sum(sb and not sa for sa, sb in mine)} |")  # fmt: skip


if __name__ == "__main__":
    main()
