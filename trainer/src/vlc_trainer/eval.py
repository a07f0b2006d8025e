"""The measures of `vlc-eval` (its options, and what --help prints: eval_cli.py)."""

from __future__ import annotations

import collections
import dataclasses
import json
import sys
from typing import Any

import numpy as np
import torch
import tqdm

from vlc_client.tasks import caption_of, resolve_tasks
from vlc_service import checkpoint
from vlc_service.model import Critic
from vlc_service.model.scoring import CaptionTokens, final_scores, step_scores
from vlc_trainer import entrypoint, eval_cli
from vlc_trainer.clips import FrameStore, even_indices, frame_rewards
from vlc_trainer.data import Dataset, DatasetError, EpisodeRecord
from vlc_trainer.eval_cli import Args  # the options live torch-free, for --help
from vlc_trainer.features import FeatureStore, build_caches
from vlc_trainer.lerobot.importer import open_dataset
from vlc_trainer.metrics import bootstrap_ci, motion, perturb, spearman, strict_auc

CONFUSABLE = [
    ("faucet-open-v3", "faucet-close-v3"),
    ("door-lock-v3", "door-unlock-v3"),
    ("push-v3", "push-back-v3"),
    ("stick-push-v3", "stick-pull-v3"),
    ("coffee-push-v3", "coffee-button-v3"),
]
MAX_FAILURES = 5


class Scorer:
    """Final and per-step scores of stored episodes, with the serving window.

    Frames come from `frames` (the motion baseline and the perturbed frames need pixels); with
    a pretrained tower, clean frames are scored from the dataset's cached tower features
    (`features`), which equal freshly computed ones (tests/trainer/test_features.py).
    """

    def __init__(self, critic: Critic, frames: FrameStore, features: FeatureStore | None = None) -> None:
        self.critic, self.frames, self.features = critic, frames, features
        self.caption_tokens = CaptionTokens(critic)

    def indices(self, record: EpisodeRecord, until_step: int | None = None) -> np.ndarray:
        """The evaluation clip: the model's max_frames spread evenly, up to `until_step` if given."""
        steps = self.frames.steps(record)
        n = len(steps) if until_step is None else int(np.searchsorted(steps, until_step, side="right"))
        return even_indices(max(n, 1), self.critic.config.max_frames)  # (F,)

    def pixels(self, record: EpisodeRecord, indices: np.ndarray, rng: np.random.Generator | None = None):
        clip = self.frames.clip(record, indices)  # (T, H, W, 3)
        return perturb(clip, rng) if rng is not None else clip

    def frame_features(self, record: EpisodeRecord, indices: np.ndarray, rng=None) -> torch.Tensor:
        """(T, W): from the cache for clean frames, else through the image encoder."""
        if self.features is not None and rng is None:
            return self.critic.frames_from_frozen(torch.from_numpy(self.features.clip(record, indices)))
        return self.critic.encode_frames(torch.from_numpy(self.pixels(record, indices, rng)))

    def clip_features(self, clips: list[tuple]) -> torch.Tensor:
        """Clips (record, indices[, rng]) -> their frame features (n, T, W)."""
        return torch.stack([self.frame_features(*c) for c in clips])  # (n, T, W)

    @torch.no_grad()
    def final(self, clips: list[tuple], captions: list[str]) -> np.ndarray:
        """Clips (record, indices[, rng]) -> final scores (N, K) under each caption."""
        text = self.caption_tokens(captions)  # (K, W)
        return final_scores(self.critic, text, clips, self.clip_features).cpu().numpy()  # (N, K)

    @torch.no_grad()
    def per_step(self, record: EpisodeRecord) -> np.ndarray:
        """The score at every stored frame, as the server computes it (window over the past)."""
        feats = self.frame_features(record, np.arange(record.n_frames))  # (F, W)
        text = self.caption_tokens([record.caption])  # (1, W)
        return step_scores(self.critic, text, feats).cpu().numpy()  # (F,)


def scene_groups(records: list[EpisodeRecord]) -> dict[tuple, list[EpisodeRecord]]:
    groups: dict[tuple, list[EpisodeRecord]] = collections.defaultdict(list)
    for r in records:
        groups[(r.task, r.scene_mt1_seed, r.scene_index)].append(r)
    return {k: sorted(v, key=lambda r: (r.policy, r.index)) for k, v in sorted(groups.items())}


def selection(scorer: Scorer, groups, hard: bool, cut: bool, rng=None) -> dict[str, dict[str, list[int]]]:
    """Per task: 1/0 per scene for the critic and for the motion baseline."""
    out: dict[str, dict[str, list[int]]] = collections.defaultdict(lambda: {"critic": [], "motion": []})
    for (task, *_), episodes in groups.items():
        noisy = [e for e in episodes if e.policy.startswith("noisy")]
        wins = [e for e in (noisy if hard else episodes) if e.success and (hard or e.policy == "expert")]
        fails = [e for e in noisy if not e.success][:MAX_FAILURES]
        if not wins or not fails:
            continue
        until = wins[0].length if cut or hard else None
        clips = [(wins[0], scorer.indices(wins[0]), rng)] + [(f, scorer.indices(f, until), rng) for f in fails]
        scores = scorer.final(clips, [caption_of(task)])[:, 0]  # (1 + n,)
        motions = np.array([motion(scorer.pixels(r, i)) for r, i, _ in clips])
        out[task]["critic"].append(int(scores[0] > scores[1:].max()))
        out[task]["motion"].append(int(motions[0] > motions[1:].max()))
    return out


def main(args: Args) -> dict[str, Any]:
    critic, config = checkpoint.load(args.checkpoint, args.device)
    data = open_dataset(args.data)  # a LeRobot dataset: its (single) import
    tasks = evaluated_tasks(args, data, config.render.width)
    records = [r for r in data if r.task in set(tasks)]
    captions = [caption_of(t) for t in tasks]
    measured = measure(scorer_for(critic, data, records, args.progress), data, records, captions, args)
    summary = summarize(args, config.version, tasks, records, captions, measured)
    table = markdown(summary)
    print(table)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / f"{args.name}.json").write_text(json.dumps(summary, indent=2) + "\n")
        (args.out / f"{args.name}.md").write_text(table + "\n")
    return summary


def evaluated_tasks(args: Args, data: Dataset, size: int) -> list[str]:
    """The tasks of --tasks that the data holds; its frames must be the size the model was trained
    on (`size` px square, its render spec's)."""
    tasks = [t for t in resolve_tasks(args.tasks) if t in set(data.tasks)]
    if not tasks:
        raise DatasetError(f"{args.data} has no episodes of {args.tasks!r}")
    render = data.render
    if (render.width, render.height) != (size, size):
        raise DatasetError(f"{args.data} has {render.width}x{render.height} frames; the model takes {size}x{size}")
    # The rest of the spec may differ on purpose (the MSAA-off study evaluates a model on frames it was not trained on).
    return tasks


def scorer_for(critic: Critic, data: Dataset, records: list[EpisodeRecord], progress: bool) -> Scorer:
    """A Scorer of `records`; a pretrained tower's features are cached beside the data first."""
    pairs = [(data, r) for r in records]
    features = None
    if critic.tower is not None:  # the tower's features, once per dataset and tower
        features = FeatureStore(pairs, build_caches(critic, pairs, progress=progress))
    return Scorer(critic, FrameStore(pairs), features)


@dataclasses.dataclass(frozen=True)
class Measured:
    """The figures per scene or episode, before the means and intervals of the table."""

    selection: dict[str, dict[str, dict[str, list[int]]]]
    """Kind of selection -> task -> "critic" / "motion" -> 1/0 per scene."""
    finals: np.ndarray
    """(N, K): each record's final score under each caption."""
    voc: dict[str, dict[str, list[float]]]
    """Outcome ("success" / "failure") -> task -> Spearman(step, score) per episode."""
    alignment: dict[str, list[float]]
    """Task -> Spearman(score, dense reward) per noisy-policy episode."""


def measure(scorer: Scorer, data: Dataset, records: list[EpisodeRecord], captions: list[str], args: Args) -> Measured:
    """Every figure of the table, per scene or episode: the scoring, which is where the time goes."""
    bar = tqdm.tqdm(total=6, desc="vlc-eval", disable=not args.progress, file=sys.stderr)
    groups = scene_groups(records)
    tables = {"selection": selection(scorer, groups, hard=False, cut=False),
              "selection_cut": selection(scorer, groups, hard=False, cut=True)}  # fmt: skip
    bar.update(2)
    tables["hard"] = selection(scorer, groups, hard=True, cut=True)
    tables["robust"] = selection(scorer, groups, hard=False, cut=False, rng=np.random.default_rng(args.seed))
    bar.update(2)
    finals = scorer.final([(r, scorer.indices(r)) for r in records], captions)  # (N, K)
    bar.update()
    voc, alignment = order_correlations(scorer, data, records)
    bar.update()
    bar.close()
    return Measured(tables, finals, voc, alignment)


def order_correlations(
    scorer: Scorer, data: Dataset, records: list[EpisodeRecord]
) -> tuple[dict[str, dict[str, list[float]]], dict[str, list[float]]]:
    """VOC (value-order correlation): Spearman(score, time) along each episode; reward alignment:
    Spearman(critic's score, Meta-World's dense reward) along each noisy-policy episode."""
    voc: dict[str, dict[str, list[float]]] = {k: collections.defaultdict(list) for k in ("success", "failure")}
    alignment: dict[str, list[float]] = collections.defaultdict(list)
    for r in records:
        steps, scores = scorer.frames.steps(r), scorer.per_step(r)
        voc["success" if r.success else "failure"][r.task].append(spearman(steps, scores))
        if r.policy.startswith("noisy"):
            after = steps >= 1  # step 0 has no reward of its own
            alignment[r.task].append(spearman(scores[after], frame_rewards(data, r)[after]))
    return voc, alignment


MEAN_KEYS = ("selection", "selection_motion", "selection_cut", "selection_cut_motion", "hard", "hard_motion",
             "robust", "auc", "r1", "voc_success", "voc_failure", "reward_alignment")  # fmt: skip


def summarize(args: Args, version: str, tasks: list[str], records: list[EpisodeRecord], captions: list[str],
              m: Measured) -> dict[str, Any]:  # fmt: skip
    """The table as JSON: per task figures, their means over tasks with 95% intervals, pooled figures."""
    own = np.array([captions.index(r.caption) for r in records])  # (N,): each record's own caption
    expert = np.array([r.success and r.policy == "expert" for r in records])  # (N,)
    per_task = per_task_figures(tasks, records, own, expert, m)
    intervals = bootstrap_intervals(tasks, m, np.random.default_rng(args.seed))
    return {
        "checkpoint": str(args.checkpoint),
        "version": version,
        "data": str(args.data),
        "tasks": len(tasks),
        "episodes": len(records),
        "successes": len([r for r in records if r.success]),
        "scenes": sum(v["scenes"] for v in per_task.values()),
        "mean": {key: _nanmean([v[key] for v in per_task.values()]) for key in MEAN_KEYS},
        "ci95": {k: [round(lo, 4), round(hi, 4)] for k, (lo, hi) in intervals.items()},
        "video_to_text_r1": _mean((m.finals.argmax(1) == own)[expert]),
        # Pooled over episodes (the per-task means are in "mean"), as earlier tables reported them.
        "spearman_success": _nanmean([v for t in tasks for v in m.voc["success"][t]]),
        "spearman_failure": _nanmean([v for t in tasks for v in m.voc["failure"][t]]),
        "confusable": confusable(tasks, records, captions, m.finals),
        "per_task": per_task,
    }


def per_task_figures(tasks: list[str], records: list[EpisodeRecord], own: np.ndarray, expert: np.ndarray,
                     m: Measured) -> dict[str, dict[str, Any]]:  # fmt: skip
    """Per task: selection rates, scene counts, AUC and R@1 of its episodes, mean VOC and alignment."""
    own_score = m.finals[np.arange(len(records)), own]  # (N,): under its own caption
    is_success = np.array([r.success for r in records])  # (N,)
    tables, per_task = m.selection, {}
    for task in tasks:
        mask = np.array([r.task == task for r in records])  # (N,)
        per_task[task] = {
            **{key: _mean(tables[key][task]["critic"]) for key in tables},
            **{f"{key}_motion": _mean(tables[key][task]["motion"]) for key in ("selection", "selection_cut", "hard")},
            "scenes": len(tables["selection"][task]["critic"]),
            "hard_scenes": len(tables["hard"][task]["critic"]),
            "auc": strict_auc(own_score[mask & is_success], own_score[mask & ~is_success]),
            "r1": _mean((m.finals.argmax(1) == own)[mask & expert]),
            "voc_success": _nanmean(m.voc["success"][task]),
            "voc_failure": _nanmean(m.voc["failure"][task]),
            "reward_alignment": _nanmean(m.alignment[task]),
        }
    return per_task


def bootstrap_intervals(tasks: list[str], m: Measured, rng: np.random.Generator) -> dict[str, tuple[float, float]]:
    """95% intervals of the means over tasks, scenes or episodes resampled within each task."""
    intervals = {}
    for key, table in m.selection.items():
        for who in ("critic", "motion"):
            name = key if who == "critic" else f"{key}_motion"
            if who == "motion" and key == "robust":
                continue
            intervals[name] = bootstrap_ci([table[t][who] for t in tasks], rng)
    for name, values in (("voc_success", m.voc["success"]), ("voc_failure", m.voc["failure"]),
                         ("reward_alignment", m.alignment)):  # fmt: skip
        intervals[name] = bootstrap_ci([values[t] for t in tasks], rng)
    return intervals


def confusable(tasks: list[str], records: list[EpisodeRecord], captions: list[str], finals: np.ndarray):
    """Per confusable pair of tasks: the share of their successes that rank their own caption above the other."""
    accuracy = {}
    for a, b in CONFUSABLE:
        if a in tasks and b in tasks:
            ia, ib = captions.index(caption_of(a)), captions.index(caption_of(b))
            right = [finals[j, ia] > finals[j, ib] for j, r in enumerate(records) if r.success and r.task == a]
            right += [finals[j, ib] > finals[j, ia] for j, r in enumerate(records) if r.success and r.task == b]
            accuracy[f"{a} / {b}"] = _mean(right)
    return accuracy


def _mean(values) -> float:
    return float(np.mean(values)) if len(values) else float("nan")


def _nanmean(values) -> float:
    values = [v for v in values if not np.isnan(v)]
    return float(np.mean(values)) if values else float("nan")


def percent(v: float | None) -> str:
    return "n/a" if v is None or np.isnan(v) else f"{100 * v:.0f}%"


def _ci(s: dict[str, Any], key: str, pct: bool = True) -> str:
    value, (low, high) = s["mean"][key], s["ci95"].get(key, (float("nan"), float("nan")))
    if pct:
        return f"{percent(value)} [{percent(low)}, {percent(high)}]"
    return f"{value:.2f} [{low:.2f}, {high:.2f}]"


def markdown(s: dict[str, Any]) -> str:
    m = s["mean"]
    lines = [
        f"Checkpoint `{s['version']}` on `{s['data']}`: {s['tasks']} tasks, {s['episodes']} episodes, "
        f"{s['scenes']} scenes. Means over tasks, [95% bootstrap interval over scenes or episodes].",
        "",
        "| metric | critic | motion baseline |",
        "|---|---|---|",
        f"| selection, 1 success vs ≤5 failures, same scene | {_ci(s, 'selection')} | {_ci(s, 'selection_motion')} |",
        f"| the same, failures cut to the success's length | {_ci(s, 'selection_cut')} | {_ci(s, 'selection_cut_motion')} |",
        f"| hard selection, noisy success vs noisy failures cut to its length | {_ci(s, 'hard')} | {_ci(s, 'hard_motion')} |",
        f"| selection, darker + noisy frames | {_ci(s, 'robust')} | |",
        f"| strict AUC success vs failure (per task) | {m['auc']:.2f} | |",
        f"| video→text R@1 over {s['tasks']} captions | {percent(s['video_to_text_r1'])} | |",
        f"| VOC: Spearman(step, score), successes | {_ci(s, 'voc_success', pct=False)} | |",
        f"| VOC: Spearman(step, score), failures | {_ci(s, 'voc_failure', pct=False)} | |",
        f"| reward alignment: Spearman(score, Meta-World dense reward), noisy episodes | "
        f"{_ci(s, 'reward_alignment', pct=False)} | |",
    ]
    if s["confusable"]:
        lines += ["", "| confusable pair (successes ranked above the other caption) | accuracy |", "|---|---|"]
        lines += [f"| {pair} | {percent(acc)} |" for pair, acc in s["confusable"].items()]
    lines += ["", "| task | selection | motion | hard (scenes) | hard motion | AUC | R@1 | VOC s / f | alignment |",
              "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for task, v in s["per_task"].items():
        lines.append(
            f"| {task} | {percent(v['selection'])} ({v['scenes']}) | {percent(v['selection_motion'])} | "
            f"{percent(v['hard'])} ({v['hard_scenes']}) | {percent(v['hard_motion'])} | {v['auc']:.2f} | {percent(v['r1'])} | "
            f"{v['voc_success']:.2f} / {v['voc_failure']:.2f} | {v['reward_alignment']:.2f} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    # `python -m vlc_trainer.eval`: this module's own main, not a second copy of it
    entrypoint.run("vlc-eval", Args, main, eval_cli.__doc__)
