"""Does a success hold once reached? Physics only, on a `vlc-bench rl` run's evaluation scenes.

Per task, seed and policy: how many of the evaluation episodes succeed, the share of the steps
from an episode's first success on that are successes (what the sparse term pays for, step by
step), and how many are still a success at the last step. The policies: Meta-World's scripted
`expert`, `still` (the expert until its first success, then a still arm: zero action), and the
final policies of the runs in --runs (`sparse`, `dense`, `vlc`, ...). No critic and no frames,
so a task and seed take seconds: it says whether a critic's score that falls after a success
follows the task (the success was let go) or not (the success holds).

    python scripts/success_holds.py --runs runs/rl-pilot --tasks coffee-button-v3 handle-press-v3 \\
        --policies expert still sparse dense vlc --seeds 0 1 --out runs/success-holds.json
"""

from __future__ import annotations

import argparse
import json
import pathlib
import statistics

import numpy as np

from vlc_trainer.bench.replay import held_share, replay, run_policy


def summary(flags: list[np.ndarray]) -> dict:
    """(T + 1,) success flags per episode -> the successes, their mean share of successful steps
    from the first success on, and the share still succeeding at the last step."""
    reached = [f for f in flags if f.any()]
    shares = [held_share(f) for f in reached]
    return {
        "episodes": len(flags), "successes": len(reached),
        "held_share": round(statistics.mean(shares), 3) if shares else None,
        "success_at_end": round(statistics.mean(bool(f[-1]) for f in reached), 3) if reached else None,
        "first_success": [int(np.argmax(f)) for f in reached],  # 1-based: flag 0 is after the reset
    }  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=pathlib.Path, help="a vlc-bench rl --out (needed for its trained policies)")
    parser.add_argument("--tasks", nargs="+", required=True)
    parser.add_argument("--policies", nargs="+", default=["expert", "still"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0], help="run seeds: scenes of evaluation_seed(seed)")
    parser.add_argument("--episodes", type=int, default=10, help="evaluation scenes per seed (vlc-actor's 10)")
    parser.add_argument("--steps", type=int, default=200, help="episode length (vlc-bench rl's 200)")
    parser.add_argument("--out", type=pathlib.Path, help="write the rows here as JSON too")
    args = parser.parse_args()
    from vlc_client.tasks import caption_of

    for task in args.tasks:
        try:
            caption_of(task)
        except ValueError as err:
            raise SystemExit(f"success_holds: {err}") from None
    import torch

    from vlc_client.actor.task_env import TaskEnv, evaluation_seed

    torch.set_num_threads(1)
    rows = {}
    for task in args.tasks:
        for seed in args.seeds:
            env = TaskEnv(task, evaluation_seed(seed), args.steps)
            for name in args.policies:
                try:
                    act = run_policy(name, task, env.env, args.runs, seed)
                except ValueError as err:
                    raise SystemExit(f"success_holds: {err}") from None
                flags = []
                for scene in range(args.episodes):
                    env.set_scene(scene)
                    flags.append(replay(env.env, act, args.steps).success)
                row = rows[f"{task}/{seed}/{name}"] = summary(flags)
                held = "n/a" if row["held_share"] is None else f"{row['held_share']:.0%}"
                end = "n/a" if row["success_at_end"] is None else f"{row['success_at_end']:.0%}"
                print(
                    f"| {task} | {seed} | {name} | {row['successes']}/{row['episodes']} | {held} | {end} |", flush=True
                )
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
