"""Issue 29's comparison whole: every seed of every arm, from the runs on this machine and the
finals recorded from runs on machines since gone (BENCHMARKS.md, "Does the critic's reward help
SAC?"), into docs/bench-rl-loop.json (each run's final, best and curve), docs/bench-rl.json (the
summary, in `vlc-bench rl`'s format) and docs/bench-rl-loop-all-seeds.png.

    .venv/bin/python scripts/rl_loop_report.py   # after vlc-bench rl ... --out runs/rl-loop-cmp

A run found finished on disk replaces its recorded entry; a recorded entry is kept (with no
curve) when its directory is gone. The variant arms (the loop with more offline successes of
the run's own task) are read from their own --out directories and reported beside the four.
"""

from __future__ import annotations

import json
import pathlib
import statistics

from vlc_trainer.bench.options import run_name
from vlc_trainer.bench.rl import curves, interval95, mean_curve, offline_alignment, steps_to_reach

STEPS, EVAL_EPISODES = 20000, 10
TASKS = {"door-close-v3": "vlc-mw50", "faucet-open-v3": "vlc-mw40", "reach-v3": "vlc-mw50"}  # task -> critic
HELD_OUT = ("faucet-open-v3",)
ARMS = {  # arm -> (vlc-bench rl --out, its reward there)
    "vlc-loop": ("runs/rl-loop-cmp", "vlc-loop"),
    "vlc": ("runs/rl-loop-cmp", "vlc"),
    "sparse": ("runs/rl-loop-cmp", "sparse"),
    "dense": ("runs/rl-loop-cmp", "dense"),
    "vlc-loop-task40": ("runs/rl-loop-task40", "vlc-loop"),
}
SEEDS = (0, 1, 2)
RUNS_JSON, SUMMARY_JSON = pathlib.Path("docs/bench-rl-loop.json"), pathlib.Path("docs/bench-rl.json")
FIGURE = pathlib.Path("docs/bench-rl-loop-all-seeds.png")


def gather(recorded: dict[str, dict]) -> dict[str, dict]:
    """Every run (task/arm/seed): from its metrics.jsonl when finished here, else as recorded."""
    runs = dict(recorded)
    for task in TASKS:
        for arm, (out, reward) in ARMS.items():
            for seed in SEEDS:
                run_dir = pathlib.Path(out) / run_name(task, reward, seed)
                curve = curves(run_dir)
                if curve and curve[-1][0] == STEPS:
                    runs[f"{task}/{arm}/{seed}"] = {
                        "final": curve[-1][1], "best": max(rate for _, rate in curve),
                        "curve": [list(point) for point in curve], "source": str(run_dir / "metrics.jsonl"),
                    }  # fmt: skip
    return dict(sorted(runs.items()))


def summarise(runs: dict[str, dict]) -> dict:
    """`vlc-bench rl`'s summary format, over every seed each arm has."""
    summary: dict = {"steps": STEPS, "eval_episodes": EVAL_EPISODES, "sac": "float32", "tasks": {}}
    for task, critic in TASKS.items():
        rows: dict = {"critic": critic, "alignment": offline_alignment(pathlib.Path("models") / critic, task),
                      "rewards": {}}  # fmt: skip
        for arm in ARMS:
            seeds = [runs[k] for k in (f"{task}/{arm}/{s}" for s in SEEDS) if k in runs]
            if not seeds:
                continue
            finals = [run["final"] for run in seeds]
            low, high = interval95(finals)
            with_curves = [run["curve"] for run in seeds if run["curve"]]
            rows["rewards"][arm] = {
                "final": round(statistics.mean(finals), 3), "final_ci95": [round(low, 3), round(high, 3)],
                "best": round(statistics.mean(run["best"] for run in seeds), 3), "seeds": len(seeds),
                "steps_to_sparse_final": None,  # filled below where sparse succeeds and every curve is here
                "_curves": with_curves,
            }  # fmt: skip
        sparse = rows["rewards"].get("sparse")
        rows["sparse_final"] = sparse["final"] if sparse else None
        for row in rows["rewards"].values():
            curves_here = row.pop("_curves")
            if rows["sparse_final"] and len(curves_here) == row["seeds"]:
                mean = mean_curve([[tuple(p) for p in c] for c in curves_here])
                row["steps_to_sparse_final"] = steps_to_reach(mean, rows["sparse_final"])
        summary["tasks"][task] = rows
    return summary


def plot(runs: dict[str, dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(TASKS), figsize=(5.2 * len(TASKS), 3.8))
    for ax, task in zip(axes, TASKS, strict=True):
        flat = []  # arms at 0% in every evaluation of every seed: their lines coincide
        for arm in ARMS:
            seeds = [runs[k] for k in (f"{task}/{arm}/{s}" for s in SEEDS) if k in runs]
            if not seeds:
                continue
            if all(run["best"] == 0 for run in seeds):
                flat.append(arm)
            here = [[tuple(p) for p in run["curve"]] for run in seeds if run["curve"]]
            label = f"{arm} ({len(seeds)} seed{'s' if len(seeds) != 1 else ''}"
            label += f", curves of {len(here)})" if len(here) != len(seeds) else ")"
            color = None
            if here:
                curve = mean_curve(here)
                (line,) = ax.plot([s for s, _ in curve], [100 * v for _, v in curve], marker="o", ms=3, label=label)
                color, label = line.get_color(), None
            # Every seed's final, its curve here or not: the table's numbers, seen.
            finals = [100 * run["final"] for run in seeds]
            ax.scatter([STEPS + 300] * len(finals), finals, marker="x", color=color, label=label, zorder=3)
        if len(flat) > 1:
            ax.text(0.5, 0.08, "at 0% throughout: " + ", ".join(flat), transform=ax.transAxes, ha="center", fontsize=7)
        ax.set_title(task + (" (critic never saw it)" if task in HELD_OUT else ""))
        ax.set_xlabel("environment steps (x: each seed's final)")
        ax.set_ylabel("success rate, %")
        ax.set_ylim(-5, 105)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(FIGURE, dpi=110)
    plt.close(fig)


def main() -> None:
    recorded = json.loads(RUNS_JSON.read_text())["runs"] if RUNS_JSON.exists() else {}
    runs = gather(recorded)
    summary = summarise(runs)
    RUNS_JSON.write_text(json.dumps({"steps": STEPS, "sac": "float32", "runs": runs}, indent=1) + "\n")
    SUMMARY_JSON.write_text(json.dumps(summary, indent=1) + "\n")
    plot(runs)
    print("| task (critic, offline alignment) | " + " | ".join(ARMS) + " |")
    print("|---|" + "---|" * len(ARMS))
    for task, rows in summary["tasks"].items():
        cells = []
        for arm in ARMS:
            row = rows["rewards"].get(arm)
            if row is None:
                cells.append("n/a")
                continue
            low, high = row["final_ci95"]
            cells.append(f"{100 * row['final']:.0f}% [{100 * low:.0f}%, {100 * high:.0f}%] / "
                         f"{100 * row['best']:.0f}% ({row['seeds']})")  # fmt: skip
        print(f"| {task} ({rows['critic']}, {rows['alignment']}) | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
