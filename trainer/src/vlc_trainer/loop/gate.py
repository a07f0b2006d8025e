"""The selection gate: does a round's critic still pick a success out of its scene's failures?

The R@1 gate (video->text retrieval of held-out successes) watches whether a video is matched
to its caption; it cannot see a critic that has learnt to score failures higher, which is what
hardening can cost on the tasks it did not mine (BENCHMARKS.md, "Rounds 2-4": selection fell
91% -> 82% while R@1 stayed at 0.95-1.00). This gate measures what vlc-eval's selection does
(the expert's success above every failure of the same scene, at most 5, under their caption;
the mean over tasks) on shared-scene data of its own (`vlc-datagen --scenes`): a set that is
neither trained on nor the one results are reported on.
"""

from __future__ import annotations

import pathlib

import numpy as np

from vlc_service.model import Critic
from vlc_trainer.clips import FrameStore
from vlc_trainer.data import DatasetError
from vlc_trainer.eval import Scorer, scene_groups, selection
from vlc_trainer.features import FeatureStore, build_caches
from vlc_trainer.lerobot.importer import open_dataset
from vlc_trainer.metrics import spearman


def captions_that_fell(reference: dict[str, dict[str, float]], now: dict[str, dict[str, float]],
                       margin: float) -> list[str]:  # fmt: skip
    """The captions of `now` whose success VOC or selection (`SelectionGate.per_caption`'s) fell by
    more than `margin` from `reference`'s; a NaN figure (no successes or scenes there) never falls."""
    return sorted(c for c, figures in now.items() if c in reference
                  and any(reference[c][k] - figures[k] > margin for k in ("voc_success", "selection")))  # fmt: skip


class SelectionGate:
    """Selection of a critic on the gate datasets' scenes of the captions it was trained on."""

    def __init__(self, critic: Critic, paths: tuple[pathlib.Path, ...], captions: list[str]) -> None:
        pairs = [(data, r) for data in map(open_dataset, paths) for r in data if r.caption in set(captions)]
        self.groups = scene_groups([r for _, r in pairs])
        if not any(r.success and r.policy == "expert" for g in self.groups.values() for r in g):
            raise DatasetError(f"the gate data {[str(p) for p in paths]} has no expert success of these captions")
        self.frames = FrameStore(pairs)
        self.features = FeatureStore(pairs, build_caches(critic, pairs, progress=False)) if critic.tower else None

    def per_caption(self, critic: Critic, captions: set[str]) -> dict[str, dict[str, float]]:
        """Each of `captions`' own figures on the gate scenes: `selection` (the share of its scenes
        where the expert's success outscores every failure) and `voc_success` (the mean Spearman
        of step and score over its successes: does its score rise while the task gets done?)."""
        was_training = critic.training
        critic.eval()
        scorer = Scorer(critic, self.frames, self.features)
        groups = {k: g for k, g in self.groups.items() if g[0].caption in captions}
        table = selection(scorer, groups, hard=False, cut=False)
        out: dict[str, dict[str, float]] = {}
        for (task, *_), group in groups.items():
            caption = group[0].caption
            vocs = [spearman(self.frames.steps(r), scorer.per_step(r)) for r in group if r.success]
            entry = out.setdefault(caption, {"vocs": [], "selection": float(np.mean(table[task]["critic"]))
                                             if table.get(task, {}).get("critic") else float("nan")})  # fmt: skip
            entry["vocs"] += vocs
        critic.train(was_training)
        return {c: {"selection": e["selection"], "voc_success": float(np.nanmean(e["vocs"])) if e["vocs"] else float("nan")}
                for c, e in out.items()}  # fmt: skip

    def __call__(self, critic: Critic) -> float:
        """The mean over tasks of the share of scenes where the success outscores every failure."""
        was_training = critic.training
        critic.eval()
        table = selection(Scorer(critic, self.frames, self.features), self.groups, hard=False, cut=False)
        critic.train(was_training)
        return float(np.mean([np.mean(t["critic"]) for t in table.values()])) if table else float("nan")
