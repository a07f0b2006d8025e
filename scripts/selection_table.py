"""Selection of checkpoints on a shared-scene dataset, with its interval, split by mined tasks.

    .venv/bin/python scripts/selection_table.py data/mw50-gate2 models/vlc-mw50 runs/replay/anchor-1 ...

One JSON line per checkpoint: selection as `vlc-eval` and `--round.gate-data` measure it (the
expert's success above every failure of its scene, the mean over tasks), its 95% bootstrap
interval (scenes resampled within tasks), and the means over the tasks `vlc-harden` mines by
default (`vlc-bench optimize`'s ten) and over the others, and each task's (`per_task`, for any
other split). Seconds per checkpoint: it reads the
dataset's cached tower features (`vlc-features`).
"""

from __future__ import annotations

import json
import pathlib
import sys

import numpy as np
import torch

from vlc_service import checkpoint
from vlc_trainer.bench.optimize_options import DEFAULT_TASKS
from vlc_trainer.eval import Scorer, selection
from vlc_trainer.loop.gate import SelectionGate
from vlc_trainer.metrics import bootstrap_ci


def mean(per_task: dict[str, list[int]], tasks) -> float | None:
    """The mean over `tasks` of each one's share of scenes won."""
    return round(float(np.mean([np.mean(per_task[t]) for t in tasks])), 4) if tasks else None


def main(data: str, *checkpoints: str) -> None:
    torch.set_num_threads(1)
    gate = None
    for path in checkpoints:
        critic, config = checkpoint.load(path)
        gate = gate or SelectionGate(critic, (pathlib.Path(data),), list(config.captions))
        table = selection(Scorer(critic, gate.frames, gate.features), gate.groups, hard=False, cut=False)
        per_task = {task: wins["critic"] for task, wins in table.items()}
        mined = [t for t in per_task if t in DEFAULT_TASKS]
        others = [t for t in per_task if t not in DEFAULT_TASKS]
        low, high = bootstrap_ci(list(per_task.values()), np.random.default_rng(0))
        print(json.dumps({"checkpoint": path, "version": config.version, "selection": mean(per_task, per_task),
                          "ci95": [round(low, 4), round(high, 4)], "tasks": len(per_task), "mined_tasks": len(mined),
                          "selection_mined": mean(per_task, mined), "selection_others": mean(per_task, others),
                          "per_task": {t: mean(per_task, [t]) for t in sorted(per_task)}}),
              flush=True)  # fmt: skip


if __name__ == "__main__":
    if len(sys.argv) < 3:
        raise SystemExit(__doc__)
    main(*sys.argv[1:])
