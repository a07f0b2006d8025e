"""The critic's score and reward of every frame of a vlc-datagen dataset, written beside it, as
a LeRobot dataset's are (lerobot/annotate.py):

    DIR/vlc/<model version>/scores.jsonl   one line per episode, appended as each is scored (resumable)
    DIR/vlc/<model version>/summary.json   per task: final reward of successes vs failures

A line holds the episode's `id` (the manifest's), `task`, `policy`, `success`, `frame_steps`
(the env step of each stored frame), `scores` (S of frames 0..t for the episode's own caption)
and `rewards` (score - score at frame 0). An episode already in scores.jsonl is not scored
again; a line cut short by a stop is dropped and scored again.
"""

from __future__ import annotations

import json
import pathlib
import sys
from typing import Any

from vlc_client.atomic_files import write_text
from vlc_trainer.data import Dataset

ANNOTATION_DIR = "vlc"
SCORES_FILE = "scores.jsonl"


def is_datagen_dataset(path: pathlib.Path) -> bool:
    return path.is_dir() and (path / "dataset.json").is_file() and (path / "manifest.jsonl").is_file()


def read_done(path: pathlib.Path) -> dict[str, dict[str, Any]]:
    """The episodes scores.jsonl holds whole (a torn last line, from a stop mid-write, is left out)."""
    done: dict[str, dict[str, Any]] = {}
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue
            done[row["id"]] = row
    return done


def annotate(data: Dataset, critic, progress: bool = True) -> dict[str, Any]:
    """Score every episode of `data` with `critic` (vlc-score's LocalCritic or ServedCritic) for
    its own caption; returns the summary, also written as summary.json."""
    from tqdm import tqdm

    from vlc_trainer.lerobot.annotate import summarise
    from vlc_trainer.score.fit import fit_frames

    out = data.root / ANNOTATION_DIR / critic.version
    out.mkdir(parents=True, exist_ok=True)
    path = out / SCORES_FILE
    done = read_done(path)
    if path.is_file():  # rewrite without a torn tail before appending
        write_text(path, "".join(json.dumps(row) + "\n" for row in done.values()))
    spec, warned, scored = critic.spec, set(), 0
    finals: dict[str, dict[str, list[float]]] = {}
    with open(path, "a") as lines:
        for record in tqdm(data.records, desc="vlc-score episodes", unit="ep", disable=not progress):
            if record.id not in done:
                episode = data.load(record)
                frames, notes = fit_frames(episode.frames, spec.width, spec.height, record.camera, spec.camera)
                for note in set(notes) - warned:  # each kind of mismatch said once, not per episode
                    print(f"vlc-score: warning: {note}", file=sys.stderr)
                    warned.add(note)
                scores = critic.score(frames, record.caption)  # (F,)
                row = {"id": record.id, "task": record.task, "policy": record.policy, "success": record.success,
                       "frame_steps": episode.frame_steps.tolist(), "scores": [round(float(s), 6) for s in scores],
                       "rewards": [round(float(s - scores[0]), 6) for s in scores]}  # fmt: skip
                lines.write(json.dumps(row) + "\n")
                lines.flush()
                done[record.id], scored = row, scored + 1
            outcome = "successes" if record.success else "failures"
            finals.setdefault(record.task, {"successes": [], "failures": [], "unknown": []})[outcome].append(
                done[record.id]["rewards"][-1]
            )
    summary = {"dataset": str(data.root), "camera": data.render.camera, "model_version": critic.version,
               "episodes": len(data), "scored_now": scored, "frames": sum(r.n_frames for r in data.records),
               "out": str(out), "tasks": {task: summarise(f) for task, f in sorted(finals.items())}}  # fmt: skip
    write_text(out / "summary.json", json.dumps(summary, indent=1) + "\n")
    return summary
