"""How much of a vlc-harden run's mined set checkpoints rank right.

    .venv/bin/python scripts/mined_ranking.py runs/harden-mw50 models/vlc-mw50 runs/replay/anchor-1 ...

One JSON line per checkpoint: P(a success's critic return > a failure's of the same caption)
over the episodes OUT/mined holds, with every mined success (the critic + sparse search's and
the scripted experts') and with the experts alone, and per caption (None without both outcomes); the return is the mean reward per step
(score_t - score_0) from the episodes' cached tower features, as a server would send it.
"""

from __future__ import annotations

import json
import pathlib
import sys

import torch

from vlc_client.render_spec import RenderSpec
from vlc_service import checkpoint
from vlc_trainer.harden import MINED
from vlc_trainer.loop.archive import EpisodeArchive
from vlc_trainer.loop.rounds import model_scores, ranking, returns_of


def main(run: str, *checkpoints: str) -> None:
    torch.set_num_threads(1)
    root = pathlib.Path(run) / MINED
    info = json.loads((root / "dataset.json").read_text())
    render = RenderSpec.from_dict(info["render"])
    # resume=True reads what is there (the archive rewrites its own index files, unchanged)
    episodes = EpisodeArchive(root, render, info["feature_spec"], 1 << 30, created_by="vlc-harden", name=MINED,
                              resume=True).load()  # fmt: skip
    experts = [i for i, e in enumerate(episodes) if e.record.policy != "mined-positive"]
    for path in checkpoints:
        critic, _ = checkpoint.load(path)
        returns = [returns_of(s) for s in model_scores(critic, episodes)]
        per_caption = {}
        for caption in sorted({e.record.caption for e in episodes}):
            own = [i for i, e in enumerate(episodes) if e.record.caption == caption]
            per_caption[caption] = rounded(ranking([episodes[i] for i in own], [returns[i] for i in own]))
        print(json.dumps({"checkpoint": path, "episodes": len(episodes),
                          "ranking_all": rounded(ranking(episodes, returns)),
                          "ranking_experts": rounded(ranking([episodes[i] for i in experts], [returns[i] for i in experts])),
                          "per_caption": per_caption}),
              flush=True)  # fmt: skip


def rounded(value: float | None) -> float | None:
    return None if value is None else round(value, 4)


if __name__ == "__main__":
    if len(sys.argv) < 3:
        raise SystemExit(__doc__)
    main(*sys.argv[1:])
