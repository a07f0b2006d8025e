"""vlc-score: what does the critic say about this video? Per-step scores and rewards of a clip.

    vlc-score clip.mp4 --caption "open the drawer"                         # the shipped critic, in process
    vlc-score clip.mp4 --caption "open the drawer" --caption "close the drawer"   # which does it believe?
    vlc-score frames/ --caption "push the button" --connect tcp/127.0.0.1:7447 --plot runs/score.png
    vlc-score data/mw50/episodes/drawer-open-v3/expert-00000.npz --rerun runs/score.rrd   # its own caption
    vlc-score ~/lerobot/my-dataset --camera observation.images.front   # annotate a whole LeRobot dataset

VIDEO is an mp4/webm/mkv/mov/avi/gif file, a folder of images (natural name order), one image,
or a dataset episode (.npz). Its frames are centre-cropped and resized to the critic's frames
(its render spec), with a warning when the picture obviously differs from what it was trained
on. score[t] is the critic's score of the window of frames 0..t, as the server computes it at
step t of a stream; reward[t] = score[t] - score[0], the reward an actor would get.

VIDEO may also be a dataset directory, a LeRobot one (format v3.0) or a vlc-datagen one: then
every episode is scored for its own task and the per-frame score and reward are written beside
it, in DIR/vlc/<model version>/ (LeRobot: rewards.parquet keyed by its `index`, `episode_index`
and `frame_index`; vlc-datagen: scores.jsonl, one line per episode id; resumable), with a
summary per task of the final reward of successes vs failures.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import sys
from typing import Annotated

import tyro

from vlc_client.keys import DEFAULT_NAMESPACE
from vlc_service.checkpoint_files import default_checkpoint, read_config


@dataclasses.dataclass(frozen=True)
class Args:
    video: Annotated[pathlib.Path, tyro.conf.Positional, tyro.conf.arg(metavar="VIDEO")]
    """An mp4/webm/mkv/mov/avi/gif file, a folder of images, one image, a dataset episode (.npz), or a dataset directory, LeRobot's or vlc-datagen's (annotated whole)."""
    caption: Annotated[tuple[str, ...], tyro.conf.UseAppendAction] = ()
    """The task in words; repeat --caption to compare several. Required, except for a dataset episode (its own caption)."""
    checkpoint: pathlib.Path = default_checkpoint()
    """The critic to load in this process (default: the shipped models/vlc-mw50); ignored with --connect."""
    connect: str | None = None
    """Ask a running vlc-server at this endpoint (e.g. tcp/127.0.0.1:7447) instead of loading a checkpoint."""
    namespace: str = DEFAULT_NAMESPACE
    """The server's bus namespace (with --connect)."""
    device: str = "cpu"
    """Torch device for the in-process critic."""
    every: int = 0
    """Print every N-th step (0: about 40 rows, and always the last)."""
    plot: pathlib.Path | None = None
    """Also write a PNG of score and reward per step of each caption here."""
    rerun: pathlib.Path | None = None
    """Also write the frames and curves as a Rerun recording (.rrd) here."""
    json_out: pathlib.Path | None = None
    """Also write the scores as JSON here ({"captions": {caption: {"scores": [...], "rewards": [...]}}, ...})."""
    timeout_s: float = 60.0
    """How long to wait for the server's answer (with --connect)."""
    camera: str | None = None
    """A LeRobot dataset's camera to score (its feature key, e.g. observation.images.front); default: its first."""
    progress: bool = True
    """Show a progress bar (a LeRobot dataset)."""

    def __post_init__(self) -> None:
        if self.every < 0 or self.timeout_s <= 0:
            raise ValueError(f"--every must be >= 0 and --timeout-s > 0, got {self.every} and {self.timeout_s}")
        if any(not c.strip() for c in self.caption):
            raise ValueError("an empty --caption: say the task in words")
        if self.rerun is not None and self.rerun.suffix != ".rrd":
            raise ValueError(f"--rerun takes a path ending in .rrd, got {self.rerun}")


def main(args: Args) -> dict:
    from vlc_trainer.score.fit import fit_frames
    from vlc_trainer.score.report import print_table, print_verdict, save_plot, save_rrd
    from vlc_trainer.score.video import read_video

    if not args.connect:
        read_config(args.checkpoint)  # a wrong --checkpoint is named before torch loads (seconds)
    from vlc_trainer.lerobot.dataset import is_lerobot_dataset
    from vlc_trainer.score.annotate_dataset import is_datagen_dataset

    if is_lerobot_dataset(args.video):
        return annotate_lerobot(args)
    if is_datagen_dataset(args.video):
        return annotate_datagen(args)
    if args.camera is not None:
        raise ValueError("--camera picks a LeRobot dataset's camera; VIDEO is not a LeRobot dataset")
    video = read_video(args.video)
    captions = list(args.caption) or ([video.caption] if video.caption else [])
    if not captions:
        raise ValueError("no caption: say what the robot should do, e.g. --caption 'open the drawer'")
    critic = open_critic(args)
    try:
        spec = critic.spec
        frames, notes = fit_frames(video.frames, spec.width, spec.height, video.camera, spec.camera)
        for note in notes:
            print(f"vlc-score: warning: {note}", file=sys.stderr)
        print(f"{video.source}: {len(frames)} frames, scored by {critic.version} ({critic.where}) at "
              f"{spec.width}x{spec.height}, camera {spec.camera}")  # fmt: skip
        scores = {caption: critic.score(frames, caption) for caption in captions}
    finally:
        critic.close()
    print_table(scores, args.every)
    print_verdict(scores)
    result = {"video": str(args.video), "model_version": critic.version, "frames": len(frames), "warnings": notes,
              "captions": {c: {"scores": s.tolist(), "rewards": (s - s[0]).tolist()} for c, s in scores.items()}}  # fmt: skip
    if args.plot:
        save_plot(scores, args.plot, f"{args.video.name}: {critic.version}")
        print(f"plot: {args.plot}")
    if args.rerun:
        save_rrd(scores, frames, args.rerun)
        print(f"recording: {args.rerun} (open with rerun {args.rerun})")
    if args.json_out:
        args.json_out.parent.mkdir(parents=True, exist_ok=True)
        args.json_out.write_text(json.dumps(result, indent=1))
    return result


def annotate_lerobot(args: Args) -> dict:
    from vlc_trainer.lerobot.annotate import annotate
    from vlc_trainer.lerobot.dataset import LeRobotDataset

    if args.caption or args.plot or args.rerun:
        raise ValueError("a LeRobot dataset is scored for each episode's own task and written beside it: "
                         "--caption, --plot and --rerun are for one video")  # fmt: skip
    data = LeRobotDataset(args.video)  # a bad dataset is named before the critic loads
    data.camera(args.camera)
    return annotate_whole(args, lambda critic: annotate(data, critic, args.camera, args.progress))


def annotate_datagen(args: Args) -> dict:
    from vlc_trainer.data import Dataset
    from vlc_trainer.score.annotate_dataset import annotate

    if args.caption or args.plot or args.rerun or args.camera:
        raise ValueError("a vlc-datagen dataset is scored for each episode's own caption, from the camera it was "
                         "rendered with, and written beside it: --caption, --camera, --plot and --rerun are for "
                         "one video (or pass one episode: DIR/episodes/<task>/<name>.npz)")  # fmt: skip
    data = Dataset(args.video)  # a bad dataset is named before the critic loads
    return annotate_whole(args, lambda critic: annotate(data, critic, args.progress))


def annotate_whole(args: Args, annotate) -> dict:
    """A dataset's annotation by the critic `args` name (`annotate(critic)` -> its summary), printed and saved."""
    from vlc_trainer.lerobot.annotate import print_summary

    critic = open_critic(args)
    try:
        summary = annotate(critic)
    finally:
        critic.close()
    print_summary(summary)
    if args.json_out:
        args.json_out.parent.mkdir(parents=True, exist_ok=True)
        args.json_out.write_text(json.dumps(summary, indent=1))
    return summary


def open_critic(args: Args):
    from vlc_trainer.score.critics import LocalCritic, ServedCritic

    if args.connect:
        return ServedCritic(args.connect, args.namespace, args.timeout_s)
    return LocalCritic(args.checkpoint, args.device)


def cli() -> None:
    from vlc_client.reward_client import CriticError, NoServerError
    from vlc_trainer.entrypoint import EXPECTED, run

    run("vlc-score", Args, main, __doc__, expected=(*EXPECTED, NoServerError, CriticError))


if __name__ == "__main__":
    cli()
