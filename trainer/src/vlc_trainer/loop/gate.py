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
from vlc_trainer.loop.caption_tuning import caption_state, moved_captions, set_caption_rows
from vlc_trainer.metrics import spearman


def captions_that_fell(reference: dict[str, dict[str, float]], now: dict[str, dict[str, float]],
                       margin: float) -> list[str]:  # fmt: skip
    """The captions of `now` whose success VOC, selection or others' kept successes
    (`SelectionGate.per_caption`'s) fell by more than `margin` from `reference`'s; a NaN figure (no
    successes or scenes there) never falls, nor does one the reference lacks."""
    return sorted(c for c, figures in now.items() if c in reference
                  and any(reference[c].get(k, float("nan")) - figures[k] > margin for k in CAPTION_FIGURES))  # fmt: skip


CAPTION_FIGURES = ("voc_success", "selection", "others_kept")


class SelectionGate:
    """Selection of a critic on the gate datasets' scenes of the captions it was trained on."""

    def __init__(self, critic: Critic, paths: tuple[pathlib.Path, ...], captions: list[str]) -> None:
        pairs = [(data, r) for data in map(open_dataset, paths) for r in data if r.caption in set(captions)]
        self.groups = scene_groups([r for _, r in pairs])
        if not any(r.success and r.policy == "expert" for g in self.groups.values() for r in g):
            raise DatasetError(f"the gate data {[str(p) for p in paths]} has no expert success of these captions")
        self.frames = FrameStore(pairs)
        self.features = FeatureStore(pairs, build_caches(critic, pairs, progress=False)) if critic.tower else None
        self.captions = sorted({r.caption for _, r in pairs})
        self.successes = [r for _, r in pairs if r.success]

    def per_caption(self, critic: Critic, captions: set[str]) -> dict[str, dict[str, float]]:
        """Each of `captions`' own figures on the gate scenes: `selection` (the share of its scenes
        where the expert's success outscores every failure), `voc_success` (the mean Spearman
        of step and score over its successes: does its score rise while the task gets done?) and
        `others_kept` (the least share, over the other captions, of their successes whose best
        caption is not this one: a caption tuned to score its task higher must not claim another
        task's videos, which would cost that task's video->text retrieval)."""
        was_training = critic.training
        critic.eval()
        scorer = Scorer(critic, self.frames, self.features)
        finals = scorer.final([(r, scorer.indices(r)) for r in self.successes], self.captions)  # (N, K)
        best = np.array(self.captions)[finals.argmax(axis=1)]  # (N,): each success's best caption
        own = np.array([r.caption for r in self.successes])  # (N,)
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
        return {c: {"selection": e["selection"], "voc_success": float(np.nanmean(e["vocs"])) if e["vocs"] else float("nan"),
                    "others_kept": min((float(np.mean(best[own == o] != c)) for o in set(own) - {c}), default=float("nan"))}
                for c, e in out.items()}  # fmt: skip

    def __call__(self, critic: Critic) -> float:
        """The mean over tasks of the share of scenes where the success outscores every failure."""
        was_training = critic.training
        critic.eval()
        table = selection(Scorer(critic, self.frames, self.features), self.groups, hard=False, cut=False)
        critic.train(was_training)
        return float(np.mean([np.mean(t["critic"]) for t in table.values()])) if table else float("nan")


def gate_captions(gate, tuned: Critic, start: Critic, fallbacks: list[Critic],
                  margin: float) -> tuple[list[str], dict[str, int], dict[str, dict]]:  # fmt: skip
    """The per-caption gate on a finished tuning, in place: each caption `tuned` moved whose own
    figures (`gate.per_caption`) fell by more than `margin` from `start`'s takes the rows of the
    first of `fallbacks` (other tunings of the same start, all in `tuned`'s layout) that moved it
    and whose figures for it hold, else `start`'s rows. Returns (the captions put back to the
    start, {caption: index of the fallback it took}, {caption: {"start": .., "tuned": ..}} of the
    figures now in `tuned`)."""
    moved = moved_captions(tuned)
    before = gate.per_caption(start, moved.union(*map(moved_captions, fallbacks)))
    after = gate.per_caption(tuned, moved)
    fell = set(captions_that_fell(before, after, margin))
    taken: dict[str, int] = {}
    for k, fallback in enumerate(fallbacks):
        candidates = (fell - set(taken)) & moved_captions(fallback)
        theirs = gate.per_caption(fallback, candidates) if candidates else {}
        held = sorted(candidates - set(captions_that_fell(before, theirs, margin)))
        set_caption_rows(tuned, held, caption_state(fallback))
        taken |= dict.fromkeys(held, k)
        after |= {c: theirs[c] for c in held}
    put_back = sorted(fell - set(taken))
    set_caption_rows(tuned, put_back, caption_state(start))
    return put_back, taken, {c: {"start": before.get(c), "tuned": after[c]} for c in sorted(after)}
