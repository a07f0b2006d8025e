"""The critic's score and reward of every frame of a LeRobot dataset, written beside it.

    DIR/vlc/<model version>/<camera>/episode-000042.parquet   one per episode, written whole (resumable)
    DIR/vlc/<model version>/<camera>/rewards.parquet          all of them, once every episode is done
    DIR/vlc/<model version>/<camera>/summary.json             per task: final reward of successes vs failures

Each row is one frame, keyed as LeRobot keys its data files: `index` (the dataset-wide frame
index), `episode_index`, `frame_index`, `timestamp`; then `vlc.score` (S of frames 0..t for the
episode's task, as the server computes it at step t of a stream) and `vlc.reward`
(score - score at frame 0, what an actor is paid). Join it onto LeRobot's frames on `index`.
An episode whose file exists is not scored again, so a stopped run resumes where it stopped.
"""

from __future__ import annotations

import json
import pathlib
import statistics
import sys
from typing import Any

import numpy as np

from vlc_client.atomic_files import replacing, write_text
from vlc_trainer.lerobot.dataset import LeRobotDataset, LeRobotEpisode

ANNOTATION_DIR = "vlc"


def annotate(data: LeRobotDataset, critic, camera: str | None = None, progress: bool = True) -> dict[str, Any]:
    """Score every episode of `data` with `critic` (vlc-score's LocalCritic or ServedCritic);
    returns the summary, also written as summary.json."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    from tqdm import tqdm

    from vlc_trainer.score.fit import FrameFit

    camera = data.camera(camera)
    out = data.root / ANNOTATION_DIR / critic.version / camera
    out.mkdir(parents=True, exist_ok=True)
    spec, warned, scored = critic.spec, set(), 0
    fit = FrameFit(spec.width, spec.height)  # the critic's frames
    finals: dict[str, dict[str, list[float]]] = {}
    for episode in tqdm(data.episodes, desc="vlc-score episodes", unit="ep", disable=not progress):
        path = out / f"episode-{episode.index:06d}.parquet"
        if not path.is_file():
            frames = data.frames(episode, camera, fit)  # (T, S, S, 3), fitted as decoded
            for note in set(fit.notes) - warned:  # each kind of mismatch said once, not per episode
                print(f"vlc-score: warning: {note}", file=sys.stderr)
                warned.add(note)
            scores = critic.score(frames, episode.task)  # (T,)
            write_atomic(pq, pa.table(episode_columns(episode, scores, data.fps)), path)
            scored += 1
        final = float(pq.read_table(path, columns=["vlc.reward"])["vlc.reward"][-1].as_py())
        outcome = {True: "successes", False: "failures", None: "unknown"}[episode.success]
        finals.setdefault(episode.task, {"successes": [], "failures": [], "unknown": []})[outcome].append(final)
    parts = [pq.read_table(out / f"episode-{e.index:06d}.parquet") for e in data.episodes]
    write_atomic(pq, pa.concat_tables(parts), out / "rewards.parquet")
    summary = {"dataset": str(data.root), "camera": camera, "model_version": critic.version, "episodes": len(data),
               "scored_now": scored, "frames": sum(e.length for e in data.episodes), "out": str(out),
               "tasks": {task: summarise(f) for task, f in sorted(finals.items())}}  # fmt: skip
    write_text(out / "summary.json", json.dumps(summary, indent=1) + "\n")
    return summary


def episode_columns(episode: LeRobotEpisode, scores: np.ndarray, fps: float) -> dict[str, Any]:
    frame = np.arange(episode.length, dtype=np.int64)  # (T,)
    scores = np.asarray(scores, dtype=np.float32)  # (T,)
    return {"index": episode.first_row + frame, "episode_index": np.full(episode.length, episode.index, np.int64),
            "frame_index": frame, "timestamp": (frame / fps).astype(np.float32), "vlc.score": scores,
            "vlc.reward": scores - scores[0]}  # fmt: skip


def summarise(finals: dict[str, list[float]]) -> dict[str, Any]:
    """Count and mean final reward per outcome, and whether successes end above failures on average."""
    row: dict[str, Any] = {}
    for outcome, values in finals.items():
        if values:
            row[outcome] = {"episodes": len(values), "mean_final_reward": round(statistics.fmean(values), 4)}
    if finals["successes"] and finals["failures"]:
        wins = [s > f for s in finals["successes"] for f in finals["failures"]]
        row["p_success_above_failure"] = round(sum(wins) / len(wins), 3)
    return row


def write_atomic(pq, table, path: pathlib.Path) -> None:
    with replacing(path) as tmp:
        pq.write_table(table, tmp)


def print_summary(summary: dict[str, Any]) -> None:
    print(f"{summary['dataset']}: {summary['episodes']} episodes ({summary['scored_now']} scored now), "
          f"{summary['frames']} frames, camera {summary['camera']}, {summary['model_version']} -> {summary['out']}")  # fmt: skip
    print("| task | successes: episodes, mean final reward | failures: episodes, mean final reward | "
          "P(success ends above failure) |")  # fmt: skip
    print("|---|---|---|---|")

    def cell(row: dict[str, Any], outcome: str) -> str:
        return f"{row[outcome]['episodes']}, {row[outcome]['mean_final_reward']:+.3f}" if outcome in row else "-"

    for task, row in summary["tasks"].items():
        print(
            f"| {task} | {cell(row, 'successes')} | {cell(row, 'failures')} | {row.get('p_success_above_failure', '-')} |"
        )
