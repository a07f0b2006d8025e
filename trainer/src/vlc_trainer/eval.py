"""vlc-eval: how good is a critic as a reward? One command, one table (JSON + markdown).

On a held-out dataset made with shared scenes (`vlc-datagen --scenes S --successes S
--failures 5S --seed <unseen>`), per task:

- selection (paper Table 3): in each scene, one expert success against up to five failures
  from the same initial state; correct when the success scores highest. Also with the
  failures cut to the success's length, and under darker, noisy frames (App. F).
- hard selection: a noisy-policy success against noisy failures of the same scene, cut to
  its length, so neither the expert's style nor the episode's length gives it away.
- video->text R@1 over the evaluated tasks' captions; strict AUC success vs failure;
  confusable caption pairs; Spearman(step, score) on successes and on failures.

Beside each selection figure, the "more pixel motion wins" baseline says what is learned.

    vlc-eval --checkpoint models/vlc-mw50 --data data/mw50-eval --out models/vlc-mw50
"""

from __future__ import annotations

import collections
import dataclasses
import json
import pathlib
import sys
from typing import Any

import numpy as np
import torch
import tqdm

from vlc_client.sim import caption_of, resolve_tasks
from vlc_service import checkpoint
from vlc_service.model import Critic, window
from vlc_trainer import entrypoint
from vlc_trainer.clips import FrameStore, even_indices
from vlc_trainer.data import Dataset, DatasetError, EpisodeRecord
from vlc_trainer.metrics import motion, perturb, spearman, strict_auc

CONFUSABLE = [
    ("faucet-open-v3", "faucet-close-v3"),
    ("door-lock-v3", "door-unlock-v3"),
    ("push-v3", "push-back-v3"),
    ("stick-push-v3", "stick-pull-v3"),
    ("coffee-push-v3", "coffee-button-v3"),
]
MAX_FAILURES = 5


@dataclasses.dataclass(frozen=True)
class Args:
    checkpoint: pathlib.Path
    """Checkpoint directory (config.json + model.safetensors)."""
    data: pathlib.Path
    """Held-out dataset with shared scenes (see the module help)."""
    out: pathlib.Path | None = None
    """Write NAME.json and NAME.md here (default: print only)."""
    name: str = "eval"
    """File stem of the written table (e.g. eval-mw10 for a held-out evaluation)."""
    tasks: str = "mw50"
    """Tasks to evaluate: mw50, mw40, mw10 or a list (only those in the data count)."""
    device: str = "cpu"
    """Torch device."""
    seed: int = 0
    """Seed of the perturbation noise."""
    progress: bool = True
    """Show a progress bar."""


class Scorer:
    """Final and per-step scores of stored episodes, with the serving window."""

    def __init__(self, critic: Critic, store: FrameStore) -> None:
        self.critic, self.store = critic, store
        self.text: dict[str, torch.Tensor] = {}

    def caption_tokens(self, captions: list[str]) -> torch.Tensor:
        for c in captions:
            if c not in self.text:
                self.text[c] = self.critic.encode_text([c])[0]
        return torch.stack([self.text[c] for c in captions])  # (K, W)

    @torch.no_grad()
    def final(self, clips: list[np.ndarray], captions: list[str]) -> np.ndarray:
        """Clips (T, H, W, 3) -> final scores (N, K) under each caption."""
        text, out = self.caption_tokens(captions), []
        for start in range(0, len(clips), 32):
            batch = torch.from_numpy(np.stack(clips[start : start + 32]))  # (n, T, H, W, 3)
            n, T = batch.shape[:2]
            feats = self.critic.encode_frames(batch.flatten(0, 1)).view(n, T, -1)  # (n, T, W)
            out.append(self.critic.pairwise_scores(text, feats)[:, :, -1].T.cpu().numpy())  # (n, K)
        return np.concatenate(out)

    def clip(self, record: EpisodeRecord, until_step: int | None = None, rng: np.random.Generator | None = None):
        steps = self.store.steps(record)
        n = len(steps) if until_step is None else int(np.searchsorted(steps, until_step, side="right"))
        clip = self.store.clip(record, even_indices(max(n, 1)))  # (12, H, W, 3)
        return perturb(clip, rng) if rng is not None else clip

    @torch.no_grad()
    def per_step(self, record: EpisodeRecord) -> np.ndarray:
        """The score at every stored frame, as the server computes it (window over the past)."""
        frames = torch.from_numpy(self.store.clip(record, np.arange(record.n_frames)))  # (F, H, W, 3)
        feats = self.critic.encode_frames(frames)  # (F, W)
        windows = torch.stack([feats[window(t)] for t in range(len(frames))])  # (F, 12, W)
        text = self.caption_tokens([record.caption]).expand(len(frames), -1)  # (F, W)
        return self.critic.score(text, windows)[:, -1].cpu().numpy()  # (F,)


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
        clips = [scorer.clip(wins[0], rng=rng)] + [scorer.clip(f, until, rng) for f in fails]
        scores = scorer.final(clips, [caption_of(task)])[:, 0]  # (1 + n,)
        motions = np.array([motion(c) for c in clips])
        out[task]["critic"].append(int(scores[0] > scores[1:].max()))
        out[task]["motion"].append(int(motions[0] > motions[1:].max()))
    return out


def main(args: Args) -> dict[str, Any]:
    critic, config = checkpoint.load(args.checkpoint, args.device)
    data = Dataset(args.data)
    tasks = [t for t in resolve_tasks(args.tasks) if t in set(data.tasks)]
    if not tasks:
        raise DatasetError(f"{args.data} has no episodes of {args.tasks!r}")
    if data.info["render"]["width"] != critic.config.image_size:
        raise DatasetError(
            f"{args.data} has {data.info['render']['width']} px frames; the model takes {critic.config.image_size}"
        )
    records = [r for r in data if r.task in set(tasks)]
    scorer = Scorer(critic, FrameStore([(data, r) for r in records]))
    groups = scene_groups(records)
    captions = [caption_of(t) for t in tasks]
    bar = tqdm.tqdm(total=6, desc="vlc-eval", disable=not args.progress, file=sys.stderr)

    easy = selection(scorer, groups, hard=False, cut=False)
    easy_cut = selection(scorer, groups, hard=False, cut=True)
    bar.update(2)
    hard = selection(scorer, groups, hard=True, cut=True)
    robust = selection(scorer, groups, hard=False, cut=False, rng=np.random.default_rng(args.seed))
    bar.update(2)

    successes = [r for r in records if r.success]
    finals = scorer.final([scorer.clip(r) for r in records], captions)  # (N, K)
    own = np.array([captions.index(r.caption) for r in records])
    own_score = finals[np.arange(len(records)), own]
    is_success = np.array([r.success for r in records])
    expert = np.array([r.success and r.policy == "expert" for r in records])
    r1 = (finals.argmax(1) == own)[expert]
    bar.update()

    monotone: dict[str, list[float]] = {"success": [], "failure": []}
    for r in records:
        rho = spearman(scorer.store.steps(r), scorer.per_step(r))
        if not np.isnan(rho):
            monotone["success" if r.success else "failure"].append(rho)
    bar.update()
    bar.close()

    per_task = {}
    for task in tasks:
        mask = np.array([r.task == task for r in records])
        per_task[task] = {
            "selection": _mean(easy[task]["critic"]),
            "selection_motion": _mean(easy[task]["motion"]),
            "selection_cut": _mean(easy_cut[task]["critic"]),
            "selection_cut_motion": _mean(easy_cut[task]["motion"]),
            "scenes": len(easy[task]["critic"]),
            "hard": _mean(hard[task]["critic"]),
            "hard_motion": _mean(hard[task]["motion"]),
            "hard_scenes": len(hard[task]["critic"]),
            "robust": _mean(robust[task]["critic"]),
            "auc": strict_auc(own_score[mask & is_success], own_score[mask & ~is_success]),
            "r1": _mean((finals.argmax(1) == own)[mask & expert]),
        }
    pairs = {}
    for a, b in CONFUSABLE:
        if a in tasks and b in tasks:
            ia, ib = captions.index(caption_of(a)), captions.index(caption_of(b))
            right = [finals[j, ia] > finals[j, ib] for j, r in enumerate(records) if r.success and r.task == a]
            right += [finals[j, ib] > finals[j, ia] for j, r in enumerate(records) if r.success and r.task == b]
            pairs[f"{a} / {b}"] = _mean(right)
    summary = {
        "checkpoint": str(args.checkpoint),
        "version": config["version"],
        "data": str(args.data),
        "tasks": len(tasks),
        "episodes": len(records),
        "successes": len(successes),
        "mean": {
            key: _nanmean([v[key] for v in per_task.values()])
            for key in (
                "selection",
                "selection_motion",
                "selection_cut",
                "selection_cut_motion",
                "hard",
                "hard_motion",
                "robust",
                "auc",
                "r1",
            )
        },
        "video_to_text_r1": _mean(r1),
        "spearman_success": _nanmean(monotone["success"]),
        "spearman_failure": _nanmean(monotone["failure"]),
        "confusable": pairs,
        "per_task": per_task,
    }
    table = markdown(summary)
    print(table)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / f"{args.name}.json").write_text(json.dumps(summary, indent=2) + "\n")
        (args.out / f"{args.name}.md").write_text(table + "\n")
    return summary


def _mean(values) -> float:
    return float(np.mean(values)) if len(values) else float("nan")


def _nanmean(values) -> float:
    values = [v for v in values if not np.isnan(v)]
    return float(np.mean(values)) if values else float("nan")


def _pct(v: float) -> str:
    return "n/a" if np.isnan(v) else f"{100 * v:.0f}%"


def markdown(s: dict[str, Any]) -> str:
    m = s["mean"]
    lines = [
        f"Checkpoint `{s['version']}` on `{s['data']}`: {s['tasks']} tasks, {s['episodes']} episodes.",
        "",
        "| metric | critic | motion baseline |",
        "|---|---|---|",
        f"| selection, 1 success vs ≤5 failures, same scene | {_pct(m['selection'])} | {_pct(m['selection_motion'])} |",
        f"| the same, failures cut to the success's length | {_pct(m['selection_cut'])} | {_pct(m['selection_cut_motion'])} |",
        f"| hard selection, noisy success vs noisy failures cut to its length | {_pct(m['hard'])} | {_pct(m['hard_motion'])} |",
        f"| selection, darker + noisy frames | {_pct(m['robust'])} | |",
        f"| strict AUC success vs failure (per task) | {m['auc']:.2f} | |",
        f"| video→text R@1 over {s['tasks']} captions | {_pct(s['video_to_text_r1'])} | |",
        f"| Spearman(step, score), successes | {s['spearman_success']:.2f} | |",
        f"| Spearman(step, score), failures | {s['spearman_failure']:.2f} | |",
    ]
    if s["confusable"]:
        lines += ["", "| confusable pair (successes ranked above the other caption) | accuracy |", "|---|---|"]
        lines += [f"| {pair} | {_pct(acc)} |" for pair, acc in s["confusable"].items()]
    lines += ["", "| task | selection | motion | hard (scenes) | robust | AUC | R@1 |", "|---|---|---|---|---|---|---|"]
    for task, v in s["per_task"].items():
        lines.append(
            f"| {task} | {_pct(v['selection'])} ({v['scenes']}) | {_pct(v['selection_motion'])} | "
            f"{_pct(v['hard'])} ({v['hard_scenes']}) | {_pct(v['robust'])} | {v['auc']:.2f} | {_pct(v['r1'])} |"
        )
    return "\n".join(lines)


def cli() -> None:
    entrypoint.run("vlc-eval", Args, main, __doc__)


if __name__ == "__main__":
    cli()
