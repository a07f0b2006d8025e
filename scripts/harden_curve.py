"""A hardening lineage as one figure: each critic's optimizer figures beside its offline selection.

    .venv/bin/python scripts/harden_curve.py --summary docs/bench-optimize.json \
        --critic start-t10x5=start --critic cascade-t10x5=cascade --critic harden-t10-tok="round 1" \
        --sparse sparse-t10x5 --offline start=runs/eval10/base/eval-mw50.json --offline cascade=runs/eval10/cascade/eval-mw50.json \
        --out docs/bench-harden-t10-curve.png

Reads the `vlc-bench optimize` summaries (`docs/bench-optimize.json`) at one budget and, where
given, a `vlc-eval` JSON per critic; plots, critic by critic in the order given, the success at
the critic's optimum, the share of pairs whose exploit ratio is below 1 and the success at
critic + sparse's optimum (each with its 95% interval over pairs), and offline selection (95%
interval over scenes). Prints the same as a markdown table. Only critics searched on the same
pairs belong in one figure: the script refuses summaries whose pair counts differ.
"""

from __future__ import annotations

import argparse
import json
import pathlib

FIGURES = (
    ("success_at_optimum", "the critic's optimum succeeds"),
    ("exploit_below_1", "exploit ratio < 1"),
    ("critic+sparse_success", "critic + sparse's optimum succeeds"),
)


def labelled(items: list[str]) -> list[tuple[str, str]]:
    pairs = [item.split("=", 1) if "=" in item else (item, item) for item in items]
    return [(key, label) for key, label in pairs]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--summary", type=pathlib.Path, default=pathlib.Path("docs/bench-optimize.json"))
    parser.add_argument("--critic", action="append", required=True, help="NAME[=LABEL], in lineage order")
    parser.add_argument("--offline", action="append", default=[], help="LABEL=PATH of a vlc-eval JSON")
    parser.add_argument("--sparse", help="the summary whose sparse search is the critic + sparse panel's reference")
    parser.add_argument("--budget", default="80")
    parser.add_argument("--out", type=pathlib.Path, required=True)
    args = parser.parse_args()

    critics = json.loads(args.summary.read_text())["critics"]
    lineage = labelled(args.critic)
    missing = [name for name, _ in lineage if name not in critics]
    if missing:
        raise SystemExit(f"{args.summary} lacks {missing}")
    unsearched = [name for name, _ in lineage if args.budget not in critics[name]["by_budget"]]
    if unsearched:
        raise SystemExit(f"{unsearched} have no figures at {args.budget} plans")
    rows = [(label, critics[name]["by_budget"][args.budget]) for name, label in lineage]
    if len({row["pairs"] for _, row in rows}) != 1:
        raise SystemExit(f"the critics were searched on different pairs: {[(lb, r['pairs']) for lb, r in rows]}")
    unread = [path for _, path in labelled(args.offline) if not pathlib.Path(path).is_file()]
    if unread:
        raise SystemExit(f"no vlc-eval JSON at {unread}")
    offline = {label: json.loads(pathlib.Path(path).read_text()) for label, path in labelled(args.offline)}

    def cell(value, ci) -> str:
        return "n/a" if value is None else f"{value:.0%} [{ci[0]:.0%}, {ci[1]:.0%}]"

    print(
        f"| critic ({rows[0][1]['pairs']} pairs, {args.budget} plans) | "
        + " | ".join(title for _, title in FIGURES)
        + " | offline selection | version |"
    )
    print("|---|" + "---|" * (len(FIGURES) + 2))
    for (name, label), (_, row) in zip(lineage, rows, strict=True):
        cells = [cell(row.get(key), row.get(f"{key}_ci95") or [0, 0]) for key, _ in FIGURES]
        ev = offline.get(label)
        cells.append(cell(ev["mean"]["selection"], ev["ci95"]["selection"]) if ev else "n/a")
        print(f"| {label} | " + " | ".join(cells) + f" | {critics[name].get('model_version', '?')} |")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [*FIGURES, ("selection", "offline selection (vlc-eval)")]
    fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels), 3.4), squeeze=False)
    x = list(range(len(rows)))
    for ax, (key, title) in zip(axes[0], panels, strict=True):
        values, lows, highs = [], [], []
        for label, row in rows:
            if key == "selection":
                ev = offline.get(label)
                value, ci = (ev["mean"]["selection"], ev["ci95"]["selection"]) if ev else (None, None)
            else:
                value, ci = row.get(key), row.get(f"{key}_ci95")
            values.append(float("nan") if value is None else 100 * value)
            lows.append(0 if value is None or ci is None else 100 * (value - ci[0]))
            highs.append(0 if value is None or ci is None else 100 * (ci[1] - value))
        ax.errorbar(x, values, yerr=[lows, highs], marker="o", capsize=4)
        if key == "critic+sparse_success" and args.sparse:  # what the sparse flag alone leads the search to
            sparse = critics[args.sparse]["by_budget"][args.budget]["sparse_success"]
            ax.axhline(100 * sparse, color="grey", linestyle="--", label=f"sparse alone {sparse:.0%}")
            ax.legend(fontsize=8, loc="lower right")
        ax.set_xticks(x, [label for label, _ in rows], rotation=20)
        ax.set_title(title, fontsize=10)
        ax.set_ylabel("%")
        ax.set_ylim(-5, 105)
        ax.grid(alpha=0.3)
    fig.suptitle(f"{rows[0][1]['pairs']} (task, scene) pairs where dense's optimum succeeds, {args.budget} plans; "
                 "95% intervals", fontsize=10)  # fmt: skip
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"figure: {args.out}")


if __name__ == "__main__":
    main()
