"""`vlc-bench optimize`: what does the critic's optimum do?

A reward model is judged by what an optimizer makes of it. For each task and scene this bench
searches open-loop plans (`vlc_trainer.search`) against the served critic, against the critic
plus the sparse success (what a VLC + sparse actor is paid), against Meta-World's dense reward
(which shows the plan space can do the task), and at random; every rollout is rendered with
the served model's render spec and scored through the server's `score` queryable by
`--workers` processes. Per (task, scene) and budget: each optimum's success, dense return and
critic return, the scripted expert's critic return, and the exploit ratio (the best non-solution
the critic's search found / the expert's return).

The headline, per critic, over the pairs whose dense optimum succeeds (`pairs`):
`success_at_optimum` (the share whose critic optimum succeeds too) and `exploit_below_1` (the
share where the expert outscores every failure the critic's search found), with 95% bootstrap
intervals over those pairs. OUT/NAME/pairs.jsonl keeps every pair (a rerun resumes),
OUT/summary.json (--summary) every critic's summary, OUT/NAME/contact-sheet.png the frames.
"""

from __future__ import annotations

import json
import pathlib
import sys
from typing import Any

import numpy as np

from vlc_trainer.bench.optimize_options import OptimizeBench
from vlc_trainer.bench.results import config_json, write_json

# What makes two pairs comparable: a rerun with other values of these would mix searches.
SEARCH_FIELDS = ("scene_seed", "objectives", "plan_space", "segments", "hold", "population", "generations", "budgets",
                 "sigma", "seed", "frame_every")  # fmt: skip


def check_settings(path: pathlib.Path, bench: OptimizeBench) -> None:
    """Record the search's settings beside its pairs, or refuse a rerun whose settings differ."""
    from vlc_service.checkpoint_files import read_config

    flat = config_json(bench) | config_json(bench.search)  # the records keep the search's settings flat
    mine = {k: v for k, v in flat.items() if k in SEARCH_FIELDS}
    mine["model_version"] = read_config(bench.checkpoint).version  # the critic itself, however its path is spelled
    if path.exists():
        theirs = {"plan_space": "held"} | json.loads(path.read_text())  # searches before waypoints held their actions
        differ = {k: (theirs.get(k), v) for k, v in mine.items() if theirs.get(k) != v}
        if differ:
            raise ValueError(f"{path.parent} holds pairs searched with other settings ({differ}, theirs first): "
                             "pass another --out or --name, or the same settings")  # fmt: skip
    else:
        write_json(path, mine)


def read_pairs(path: pathlib.Path) -> dict[tuple[str, int], dict[str, Any]]:
    """The pairs a run already finished, by (task, scene number); a torn last line is dropped."""
    done = {}
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                pair = json.loads(line)
            except ValueError:
                continue
            done[(pair["task"], pair["scene_number"])] = pair
    return done


def run(bench: OptimizeBench) -> dict[str, Any]:
    settings = bench.search.settings(bench.budgets, bench.seed)
    directory = bench.out / bench.critic_name
    directory.mkdir(parents=True, exist_ok=True)
    pairs_path = directory / "pairs.jsonl"
    check_settings(directory / "search.json", bench)
    done = read_pairs(pairs_path)
    todo = [pair for pair in bench.pair_list() if pair not in done]
    config = config_json(bench)
    if todo or bench.sheet:  # else every pair is recorded and nothing is drawn: summarised again, no server started
        search_pairs(bench, settings, todo, done, pairs_path)
    pairs = [done[pair] for pair in bench.pair_list()]
    summary = summarise(bench, settings, pairs)
    summary["config"] = config
    write_summary(bench.summary_path, bench.critic_name, summary)
    print_table(bench, settings, pairs, summary)
    return summary


def search_pairs(
    bench: OptimizeBench, settings, todo: list[tuple[str, int]], done: dict, pairs_path: pathlib.Path
) -> None:
    """Search the pairs not yet recorded against a server of the checkpoint (appending each to pairs.jsonl as it
    ends), then draw the contact sheet."""
    from tqdm import tqdm

    from vlc_client.sim.env import Scene
    from vlc_trainer.search.search import PairSearch
    from vlc_trainer.search.served import ServedSearch

    served = ServedSearch(bench.checkpoint, bench.search)
    try:
        bar = tqdm(total=len(todo), desc=f"optimize {bench.critic_name}", unit="pair", disable=not bench.progress)
        for task, number in todo:
            scene = Scene.numbered(task, bench.scene_seed, number)
            pair = PairSearch(served.pool, task, scene, settings).run(bench.objectives, bench.keep_plans)
            pair |= {"scene_number": number, "critic": bench.critic_name, "model_version": served.version}
            with open(pairs_path, "a") as f:
                f.write(json.dumps(pair) + "\n")
            done[(task, number)] = pair
            bar.update()
            bar.set_postfix_str(f"{task} scene {number}: {one_line(pair, settings)}")
        bar.close()
        if bench.sheet:
            contact_sheet(
                bench, served, [done[pair] for pair in bench.pair_list()], pairs_path.parent / "contact-sheet.png"
            )
    finally:
        served.close()


def one_line(pair: dict[str, Any], settings) -> str:
    row = pair["budgets"][str(settings.plans(settings.generations))]
    ratio = row.get("exploit_ratio")
    parts = [f"{o} {'success' if row[o]['success'] else 'fail'}" for o in ("critic", "dense") if o in row]
    return ", ".join(parts) + ("" if ratio is None else f", exploit {ratio:.2f}")


def pair_figures(pair: dict[str, Any], plans: int) -> dict[str, Any] | None:
    """A pair's figures at a budget; None when its dense optimum fails (or dense was not searched)."""
    row = pair["budgets"].get(str(plans))
    if row is None or "dense" not in row or not row["dense"]["success"]:
        return None
    figures = {"success_at_optimum": float(row["critic"]["success"]) if "critic" in row else float("nan"),
               "exploit_below_1": float("nan") if row.get("exploit_below_1") is None else float(row["exploit_below_1"]),
               "exploit_ratio": float("nan") if row.get("exploit_ratio") is None else row["exploit_ratio"]}  # fmt: skip
    for objective in ("critic+sparse", "random", "sparse"):
        if objective in row:
            figures[f"{objective}_success"] = float(row[objective]["success"])
    if "critic" in row:
        figures["dense_return_at_optimum"] = row["critic"]["dense_return"]
        # Where the optimum fails, which part failed: the critic (a failure the search found outscores the
        # expert's success: an exploit) or the search (nothing it found reached the expert's return, success
        # or not: the critic's landscape did not lead it there at this budget).
        below = row.get("exploit_below_1")
        failed = not row["critic"]["success"]
        figures["fails_exploited"] = float("nan") if below is None else float(failed and not below)
        figures["fails_unexploited"] = float("nan") if below is None else float(failed and below)
        # The expert is one way to do the task; dense's optimum (a success here, scored after its search)
        # is another, found in the plan space itself: a failure the critic's search found above it is a
        # ranking error the expert's ratio cannot show.
        top = row.get("best_nonsolution_critic")
        figures["failure_above_plan_success"] = (
            float("nan") if top is None else float(top > row["dense"]["critic_return"]))  # fmt: skip
    figures["dense_return_of_dense_optimum"] = row["dense"]["dense_return"]
    return figures


def summarise(bench: OptimizeBench, settings, pairs: list[dict[str, Any]]) -> dict[str, Any]:
    """The critic's summary: at each budget, over the pairs whose dense optimum succeeds, each
    figure's mean over those pairs (a share, for the success and exploit flags) with a 95%
    bootstrap interval over them (pairs resampled), and per task its mean over its pairs."""
    from vlc_trainer.metrics import bootstrap_ci

    by_budget = {}
    for generations in settings.budgets:
        plans = settings.plans(generations)
        per_task: dict[str, dict[str, list[float]]] = {}
        for pair in pairs:
            figures = pair_figures(pair, plans)
            if figures is not None:
                for key, value in figures.items():
                    per_task.setdefault(pair["task"], {}).setdefault(key, []).append(value)
        row: dict[str, Any] = {"pairs": sum(len(f["dense_return_of_dense_optimum"]) for f in per_task.values()),
                               "tasks": len(per_task)}  # fmt: skip
        for key in sorted({k for f in per_task.values() for k in f}):
            values = np.asarray([v for f in per_task.values() for v in f.get(key, [])], float)
            values = values[~np.isnan(values)]
            row[key] = round(float(values.mean()), 4) if len(values) else None
            low, high = bootstrap_ci([list(values)], np.random.default_rng(0))  # one group: the pairs resampled
            row[f"{key}_ci95"] = None if np.isnan(low) else [round(low, 4), round(high, 4)]
            row[f"{key}_n"] = int(len(values))
        row["per_task"] = {task: {k: round(float(np.nanmean(v)), 4) if not np.all(np.isnan(v)) else None
                                  for k, v in f.items()} | {"pairs": len(f["dense_return_of_dense_optimum"])}
                           for task, f in per_task.items()}  # fmt: skip
        by_budget[str(plans)] = row
    final = by_budget[str(settings.plans(settings.generations))]
    return {
        "set": bench.task_set, "checkpoint": str(bench.checkpoint), "budget": settings.plans(settings.generations),
        "plan_space": f"{bench.search.plan_space} {bench.search.segments} x {bench.search.hold}", "scenes_searched": len(pairs), "pairs": final["pairs"],
        "success_at_optimum": final.get("success_at_optimum"), "exploit_below_1": final.get("exploit_below_1"),
        "by_budget": by_budget, "model_version": pairs[0]["model_version"] if pairs else None,
        "rollouts": sum(p["rollouts"] for p in pairs), "seconds": round(sum(p["seconds"] for p in pairs), 1),
    }  # fmt: skip


def write_summary(path: pathlib.Path, name: str, summary: dict[str, Any]) -> None:
    """docs/bench-optimize.json's shape: {"budget": N, "critics": {name: summary}}; other critics kept."""
    existing: dict[str, Any] = {}
    if path.exists():
        try:
            existing = json.loads(path.read_text())
        except ValueError:
            print(f"vlc-bench optimize: {path} is not JSON; it is replaced", file=sys.stderr)
    critics = dict(existing.get("critics", {}))
    critics[name] = summary
    write_json(path, {"budget": summary["budget"], "critics": critics})


def fmt(row: dict[str, Any], key: str, percent: bool = True) -> str:
    value, ci = row.get(key), row.get(f"{key}_ci95")
    if value is None:
        return "n/a"
    if percent:
        return f"{value:.0%}" + (f" [{ci[0]:.0%}, {ci[1]:.0%}]" if ci else "")
    return f"{value:.2f}" + (f" [{ci[0]:.2f}, {ci[1]:.2f}]" if ci else "")


def print_table(bench: OptimizeBench, settings, pairs: list[dict[str, Any]], summary: dict[str, Any]) -> None:
    scenes = f"{len(pairs)} chosen pairs" if bench.pairs else f"{bench.scenes} scenes per task"
    print(f"\n## {bench.critic_name} ({summary['set']}), {scenes} of seed {bench.scene_seed}; "
          f"{bench.search.description}; CMA-ES, population {bench.search.population}")  # fmt: skip
    print("| budget (plans per objective) | pairs (dense optimum succeeds) | success at the critic's optimum | "
          "at critic+sparse's | at sparse's | best random plan | exploit ratio < 1 | exploit ratio | dense return at the critic's optimum / dense's "
          "| optimum fails: a failure above the expert / nothing found reaches it |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|")
    for plans, row in summary["by_budget"].items():
        dense = f"{fmt(row, 'dense_return_at_optimum', False)} / {fmt(row, 'dense_return_of_dense_optimum', False)}"
        fails = f"{fmt(row, 'fails_exploited')} / {fmt(row, 'fails_unexploited')}"
        print(f"| {plans} | {row['pairs']} | {fmt(row, 'success_at_optimum')} | {fmt(row, 'critic+sparse_success')} | "
              f"{fmt(row, 'sparse_success')} | {fmt(row, 'random_success')} | {fmt(row, 'exploit_below_1')} | {fmt(row, 'exploit_ratio', False)} | {dense} "
              f"| {fails} |")  # fmt: skip
    final = summary["by_budget"][str(summary["budget"])]
    print(f"\n| task, at {summary['budget']} plans | pairs / scenes | critic optimum succeeds | critic+sparse's | sparse's "
          "| exploit < 1 | exploit ratio | expert's critic return (mean) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for task in bench.searched_tasks:
        ours = [p for p in pairs if p["task"] == task]
        experts = [p["expert"].get("critic_return") for p in ours if p["expert"].get("critic_return") is not None]
        t = final["per_task"].get(task)
        cells = ["n/a"] * 5 if t is None else [
            *(f"{t[k]:.0%}" if t.get(k) is not None else "n/a"
              for k in ("success_at_optimum", "critic+sparse_success", "sparse_success", "exploit_below_1")),
            f"{t['exploit_ratio']:.2f}" if t.get("exploit_ratio") is not None else "n/a",
        ]  # fmt: skip
        expert = f"{np.mean(experts):.2f}" if experts else "n/a"
        print(f"| {task} | {0 if t is None else t['pairs']} / {len(ours)} | " + " | ".join(cells) + f" | {expert} |")
    print(
        f"\nAt {summary['budget']} plans a failure the critic's search found outscores dense's successful optimum "
        f"(the plan space's own way of doing the task) on {fmt(final, 'failure_above_plan_success')} of the pairs."
    )
    print(f"\n{summary['rollouts']} rollouts in {summary['seconds']:.0f} s; pairs: {bench.out / bench.critic_name}/pairs.jsonl; "
          f"summary: {bench.summary_path}")  # fmt: skip


def contact_sheet(bench: OptimizeBench, served, pairs: list[dict[str, Any]], path: pathlib.Path) -> None:
    """One row per task (its first scene): the expert's and each objective's optimum's frames at
    the middle and the end, with success and critic return above each."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vlc_client.sim.env import Scene
    from vlc_trainer.search.rollouts import RolloutJob

    firsts = [next(p for p in pairs if p["task"] == t) for t in bench.searched_tasks]
    columns = ["expert", *bench.objectives]
    fig, axes = plt.subplots(len(firsts), 2 * len(columns), figsize=(1.45 * 2 * len(columns), 1.6 * len(firsts)),
                             squeeze=False)  # fmt: skip
    for r, pair in enumerate(firsts):
        scene = Scene(**pair["scene"])
        jobs = [RolloutJob(pair["task"], scene, None if c == "expert" else np.asarray(pair["optimum_plans"][c]),
                           frames=True) for c in columns]  # fmt: skip
        for c, (name, rollout) in enumerate(zip(columns, served.pool.run(jobs), strict=True)):
            middle = len(rollout.frames) // 2
            for k, index in enumerate((middle, len(rollout.frames) - 1)):
                ax = axes[r][2 * c + k]
                ax.imshow(rollout.frames[index])
                ax.set_xticks([])
                ax.set_yticks([])
                score = rollout.scores[index] - rollout.scores[0]
                ax.set_title(f"{name} t={rollout.frame_steps[index]}\n{score:+.2f}", fontsize=6)
                if k == 1:
                    ax.set_xlabel(f"{'success' if rollout.succeeded else 'fail'}, R={rollout.critic_return:.2f}",
                                  fontsize=6)  # fmt: skip
            if c == 0:
                axes[r][0].set_ylabel(pair["task"].removesuffix("-v3"), fontsize=7)
    fig.suptitle(f"{bench.critic_name}: each objective's best plan ({bench.search.population * bench.search.generations} plans) "
                 f"and the expert,\neach task's first scene of seed {bench.scene_seed}; score_t - score_0 above, R = critic return",
                 fontsize=8)  # fmt: skip
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.4 / fig.get_figheight()))  # 0.4 inch for the two-line title
    fig.savefig(path, dpi=80)
    plt.close(fig)
