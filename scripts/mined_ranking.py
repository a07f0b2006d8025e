"""How much of a vlc-harden run's mined set checkpoints rank right.

    .venv/bin/python scripts/mined_ranking.py runs/harden-mw50 models/vlc-mw50 runs/replay/anchor-1 ...
    .venv/bin/python scripts/mined_ranking.py --bootstrap 2000 runs/mined-rl-eval models/vlc-mw50 ...

One JSON line per checkpoint: P(a success's critic return > a failure's of the same caption)
over the episodes OUT/mined holds, with every mined success (the critic + sparse search's and
the scripted experts') and with the experts alone, and per caption (None without both outcomes); the return is the mean reward per step
(score_t - score_0) from the episodes' cached tower features, as a server would send it.
With --bootstrap N, each caption's figure also gets a 95% percentile interval over N resamples
of its scenes (scripts/mine_policies.py's episodes: every policy played the same scenes, so a
scene is resampled with all its episodes; another source's episodes are resampled one by one).
"""

from __future__ import annotations

import json
import pathlib
import sys

import numpy as np
import torch

from vlc_client.render_spec import RenderSpec
from vlc_service import checkpoint
from vlc_trainer.harden import MINED
from vlc_trainer.loop.archive import EpisodeArchive
from vlc_trainer.loop.rounds import model_scores, ranking, returns_of


def main(run: str, *checkpoints: str, bootstrap: int = 0) -> None:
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
            ours, our_returns = [episodes[i] for i in own], [returns[i] for i in own]
            figure = rounded(ranking(ours, our_returns))
            if bootstrap and figure is not None:
                low, high = scene_interval(ours, our_returns, bootstrap)
                per_caption[caption] = {"ranking": figure, "ci95": [rounded(low), rounded(high)]}
            else:
                per_caption[caption] = figure
        print(json.dumps({"checkpoint": path, "episodes": len(episodes),
                          "ranking_all": rounded(ranking(episodes, returns)),
                          "ranking_experts": rounded(ranking([episodes[i] for i in experts], [returns[i] for i in experts])),
                          "per_caption": per_caption}),
              flush=True)  # fmt: skip


def scene_interval(episodes: list, returns: list[float], resamples: int, seed: int = 0) -> tuple[float, float]:
    """95% percentile interval of `ranking` over resamples of the episodes' scenes (with replacement);
    a resample without both outcomes is skipped."""
    scenes: dict[str, list[int]] = {}
    for i, e in enumerate(episodes):
        source = e.record.source  # mine_policies.py's "mine_policies:TASK/POLICY-SEED/SCENE_SEED/SCENE"
        scenes.setdefault(source.rsplit("/", 1)[1] if source.startswith("mine_policies:") else f"#{i}", []).append(i)
    groups = list(scenes.values())
    rng = np.random.default_rng(seed)
    figures = []
    for _ in range(resamples):
        picked = [i for g in rng.integers(0, len(groups), size=len(groups)) for i in groups[g]]
        figure = ranking([episodes[i] for i in picked], [returns[i] for i in picked])
        if figure is not None:
            figures.append(figure)
    low, high = np.percentile(figures, [2.5, 97.5])
    return float(low), float(high)


def rounded(value: float | None) -> float | None:
    return None if value is None else round(value, 4)


def parse(argv: list[str]) -> tuple[list[str], int]:
    """(the run and its checkpoints, the bootstrap's resamples: 0 for none); a usage error exits."""
    resamples = 0
    if argv[:1] == ["--bootstrap"]:
        if len(argv) < 2 or not argv[1].isdigit():
            raise SystemExit("mined_ranking: --bootstrap takes a number of resamples\n" + __doc__)
        resamples, argv = int(argv[1]), argv[2:]
    if len(argv) < 2:
        raise SystemExit(__doc__)
    return argv, resamples


if __name__ == "__main__":
    paths, resamples = parse(sys.argv[1:])
    main(*paths, bootstrap=resamples)
