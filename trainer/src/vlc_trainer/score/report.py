"""What `vlc-score` shows: a per-step table, which caption the critic believes, a plot, an .rrd."""

from __future__ import annotations

import pathlib

import numpy as np

MAX_ROWS = 40  # --every 0 prints about this many steps (and always the last)


def print_table(scores: dict[str, np.ndarray], every: int) -> None:
    """Step, then score and reward (score_t - score_0) per caption."""
    captions = list(scores)
    steps = len(next(iter(scores.values())))
    every = every or max(1, -(-steps // MAX_ROWS))
    shown = sorted(set(range(0, steps, every)) | {steps - 1})
    names = [f"c{i}" for i in range(len(captions))] if len(captions) > 1 else ["score"]
    if len(captions) > 1:
        for name, caption in zip(names, captions, strict=True):
            print(f"{name}: {caption!r}")
    header = " | ".join(f"{n} score | {n} reward" if len(captions) > 1 else "score | reward" for n in names)
    print(f"\n| step | {header} |\n|---|" + "---|---|" * len(captions))
    for t in shown:
        cells = " | ".join(f"{s[t]:.4f} | {s[t] - s[0]:+.4f}" for s in scores.values())
        print(f"| {t} | {cells} |")
    if every > 1:
        print(f"(every {every}th step of {steps}, and the last; --every 1 prints all)")


def print_verdict(scores: dict[str, np.ndarray]) -> None:
    """The captions ranked by their score at the last step, the one the critic believes first."""
    ranked = sorted(scores.items(), key=lambda kv: -float(kv[1][-1]))
    print("\ncaption | final score | final reward (score_T - score_0)\n---|---|---")
    for caption, s in ranked:
        print(f"{caption!r} | {s[-1]:.4f} | {s[-1] - s[0]:+.4f}")
    if len(ranked) > 1:
        print(f"\nthe critic believes: {ranked[0][0]!r}")


def save_plot(scores: dict[str, np.ndarray], path: pathlib.Path, title: str) -> None:
    """Score per step of each caption, and its reward, in one PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for caption, s in scores.items():
        top.plot(s, label=caption)
        bottom.plot(s - s[0], label=caption)
    top.set_ylabel("score S(window_t, caption)")
    bottom.set_ylabel("reward score_t - score_0")
    bottom.set_xlabel("step (video frame)")
    top.set_title(title, fontsize=9)
    top.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def save_rrd(scores: dict[str, np.ndarray], frames: np.ndarray, path: pathlib.Path) -> None:
    """The fitted frames and each caption's score and reward on one step timeline, as an .rrd."""
    import rerun as rr

    recording = rr.RecordingStream("vlc-score")
    path.parent.mkdir(parents=True, exist_ok=True)
    recording.save(path)
    steps = np.arange(len(frames))
    for i, (caption, s) in enumerate(scores.items()):
        recording.log(f"score/c{i}", rr.SeriesLines(names=[caption]), static=True)
        recording.log(f"reward/c{i}", rr.SeriesLines(names=[caption]), static=True)
        for entity, values in ((f"score/c{i}", s), (f"reward/c{i}", s - s[0])):
            recording.send_columns(entity, indexes=[rr.TimeColumn("step", sequence=steps)],
                                   columns=rr.Scalars.columns(scalars=values.astype(np.float64)))  # fmt: skip
    for t, frame in enumerate(frames):
        recording.set_time("step", sequence=t)
        recording.log("camera", rr.Image(frame))
    recording.flush()
    recording.disconnect()
