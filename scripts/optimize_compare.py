"""Critics side by side from `vlc-bench optimize` summaries: the before/after table of a hardening.

    .venv/bin/python scripts/optimize_compare.py docs/bench-optimize.json vlc-mw50 vlc-mw50-hardened-r1

Prints, at each budget the critics share, the headline figures of each (means over tasks with
95% intervals over scenes), then one row per task: pairs whose dense optimum succeeds, success
at the critic's optimum, the share of pairs with an exploit ratio below 1, the median exploit
ratio and the dense return at the critic's optimum, critic by critic.
"""

from __future__ import annotations

import json
import pathlib
import sys


def cell(value, ci=None, percent=True) -> str:
    if value is None:
        return "n/a"
    text = f"{value:.0%}" if percent else f"{value:.2f}"
    if ci:
        text += f" [{ci[0]:.0%}, {ci[1]:.0%}]" if percent else f" [{ci[0]:.2f}, {ci[1]:.2f}]"
    return text


def main(path: str, *names: str) -> None:
    critics = json.loads(pathlib.Path(path).read_text())["critics"]
    missing = [n for n in names if n not in critics]
    if missing or not names:
        raise SystemExit(f"{path} has critics {sorted(critics)}; asked for {list(names)}")
    budgets = sorted(set.intersection(*(set(critics[n]["by_budget"]) for n in names)), key=int)
    for budget in budgets:
        print(f"\n### {budget} plans per objective")
        print(
            "| critic | set | pairs (dense optimum succeeds) | success at the critic's optimum | exploit ratio < 1 "
            "| exploit ratio (mean) | at critic+sparse's optimum | dense return at the critic's optimum |"
        )
        print("|---|---|---|---|---|---|---|---|")
        for name in names:
            row = critics[name]["by_budget"][budget]
            print(
                f"| {name} | {critics[name]['set']} | {row['pairs']} | "
                f"{cell(row.get('success_at_optimum'), row.get('success_at_optimum_ci95'))} | "
                f"{cell(row.get('exploit_below_1'), row.get('exploit_below_1_ci95'))} | "
                f"{cell(row.get('exploit_ratio'), row.get('exploit_ratio_ci95'), False)} | "
                f"{cell(row.get('critic+sparse_success'), row.get('critic+sparse_success_ci95'))} | "
                f"{cell(row.get('dense_return_at_optimum'), row.get('dense_return_at_optimum_ci95'), False)} |"
            )
    budget = budgets[-1]
    tasks = sorted(set().union(*(critics[n]["by_budget"][budget]["per_task"] for n in names)))
    print(f"\n### Per task, {budget} plans (" + " / ".join(names) + ")")
    print(
        "| task | pairs | success at the critic's optimum | exploit ratio < 1 | exploit ratio | dense return at the optimum |"
    )
    print("|---|---|---|---|---|---|")
    for task in tasks:
        rows = [critics[n]["by_budget"][budget]["per_task"].get(task, {}) for n in names]
        cells = [
            " / ".join(cell(r.get(key), percent=percent) for r in rows)
            for key, percent in (
                ("success_at_optimum", True),
                ("exploit_below_1", True),
                ("exploit_ratio", False),
                ("dense_return_at_optimum", False),
            )
        ]
        pairs = " / ".join(str(r.get("pairs", 0)) for r in rows)
        print(f"| {task} | {pairs} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main(*sys.argv[1:])
