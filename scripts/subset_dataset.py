"""A dataset directory that lists only some episodes of another, for like-for-like comparisons.

`vlc-datagen` gives every episode a seed and scene of its own from (seed, task, policy, index),
so a smaller run with the same --seed makes the first episodes of a bigger one again, step
for step. This script cuts the bigger one down to what the smaller run made, so that two
datasets differing only in rendering (e.g. 96 px vs 128 px) hold the same episodes:

    python scripts/subset_dataset.py data/mw50-paper data/mw40-sub12 --tasks mw40 --per-policy 12 \
        --policies expert noisy-0.7

The episode files are symlinked (nothing is copied); `dataset.json` is the source's, so the
subset's tower-feature cache (its own features/ directory) is keyed like the source's.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import shutil

from vlc_client.tasks import resolve_tasks
from vlc_trainer.data import Dataset, DatasetError


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("source", type=pathlib.Path, help="the vlc-datagen dataset to cut down")
    parser.add_argument("out", type=pathlib.Path, help="the new dataset directory (must not exist)")
    parser.add_argument("--tasks", default="mw50", help="mw50, mw40, mw10 or a comma-separated list")
    parser.add_argument("--per-policy", type=int, required=True, help="keep episode indices below this")
    parser.add_argument("--policies", nargs="+", required=True, help="policy names to keep (e.g. expert noisy-0.7)")
    args = parser.parse_args()
    if args.out.exists():
        parser.error(f"{args.out} exists; choose a new directory")
    try:
        source = Dataset(args.source)
        tasks = set(resolve_tasks(args.tasks))
    except (DatasetError, ValueError, OSError) as e:
        parser.error(str(e))
    keep = [r for r in source if r.task in tasks and r.policy in args.policies and r.index < args.per_policy]
    if not keep:
        parser.error("no episode of the source matches")
    args.out.mkdir(parents=True)
    shutil.copy(args.source / "dataset.json", args.out / "dataset.json")
    with open(args.source / "manifest.jsonl") as f:
        lines = {json.loads(line)["id"]: line for line in f if line.strip()}
    with open(args.out / "manifest.jsonl", "w") as f:
        for record in keep:
            target = args.out / record.file
            target.parent.mkdir(parents=True, exist_ok=True)
            target.symlink_to((args.source / record.file).resolve())
            f.write(lines[record.id].rstrip("\n") + "\n")
    print(f"{args.out}: {len(keep)} episodes of {len(tasks & set(source.tasks))} tasks from {args.source}")


if __name__ == "__main__":
    main()
