"""Which tasks a plan space reaches: CMA-ES against Meta-World's dense reward, physics only.

No critic and no rendering: for each task and evaluation scene, the search `vlc-bench optimize`
runs for its `dense` objective (population 16, seed 0), and whether its best plan (and any plan
it played) succeeds. A task no plan of the space can do cannot show whether a critic's optimum
does it, so this chooses the plan space and the tasks before the critic is searched.

    python scripts/plan_space_reach.py --plan-space waypoints --segments 5 --hold 30 --generations 5
"""

from __future__ import annotations

import argparse
import json

from vlc_client.sim.env import Scene, SceneBank, bare_env, reset_to_scene
from vlc_client.sim.rollout import play as play_policy
from vlc_client.tasks import MW10, resolve_tasks
from vlc_trainer.bench.optimize_options import EVAL_SCENE_SEED
from vlc_trainer.search.plans import PLAN_KINDS, CMASearch, PlanSpace


def play(env, bank: SceneBank, scene: Scene, space: PlanSpace, plan) -> tuple[float, bool]:
    """One plan from `scene`: its dense return and whether any step succeeded."""
    episode = play_policy(env, reset_to_scene(env, bank, scene), space.policy(plan), space.steps)
    return float(episode.rewards.sum()), bool(episode.success.any())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plan-space", choices=PLAN_KINDS, default="waypoints")
    parser.add_argument("--segments", type=int, default=5)
    parser.add_argument("--hold", type=int, default=30)
    parser.add_argument("--population", type=int, default=16)
    parser.add_argument("--generations", type=int, default=5)
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--tasks", default=",".join(MW10), help="mw50, mw40, mw10 or a comma list")
    args = parser.parse_args()
    try:
        space, tasks = PlanSpace(args.segments, args.hold, args.plan_space), resolve_tasks(args.tasks)
    except ValueError as err:  # an unknown task, a plan of no segment: say so, run nothing
        parser.error(str(err))
    if min(args.population, args.generations, args.scenes) < 1:
        parser.error("--population, --generations and --scenes must be >= 1")
    bank, rows = SceneBank(), []
    for task in tasks:
        env = bare_env(task)
        env.max_path_length = space.steps
        for number in range(args.scenes):
            scene = Scene.numbered(task, EVAL_SCENE_SEED, number)

            search, best, any_success = CMASearch(space, args.population, seed=0), (-1e9, False), False
            for _ in range(args.generations):
                plans = search.ask()
                played = [play(env, bank, scene, space, plan) for plan in plans]
                search.tell(plans, [dense for dense, _ in played])
                best, any_success = max(best, *played), any_success or any(s for _, s in played)
            rows.append({"task": task, "scene": number, "dense_return": round(best[0], 1), "best_succeeds": best[1],
                         "any_plan_succeeds": any_success})  # fmt: skip
            print(json.dumps(rows[-1]), flush=True)
    reached = sum(r["best_succeeds"] for r in rows)
    print(json.dumps({"plan_space": f"{args.plan_space} {args.segments} x {args.hold}",
                      "plans": args.population * args.generations, "pairs": len(rows), "dense_optimum_succeeds": reached,
                      "tasks_reached": sorted({r["task"] for r in rows if r["best_succeeds"]})}))  # fmt: skip


if __name__ == "__main__":
    main()
