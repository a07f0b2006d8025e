"""Write tests/trainer/lerobot/data/metaworld-v30: Meta-World episodes as a LeRobot dataset, made by
LeRobot's own API (`LeRobotDataset.create`, `add_frame`, `save_episode`, `finalize`).

LeRobot cannot be installed beside this project's pins (lerobot 0.4.4, the newest for Python
3.11, wants torch < 2.11, av < 16, rerun-sdk < 0.27 and huggingface-hub < 0.36), so its dataset
writer runs from .lerobot/ on top of this venv (`make install-lerobot`), and the small result is
committed for the quick tests (which read it with the project's own reader, no LeRobot needed):

    make install-lerobot
    PYTHONPATH=.lerobot .venv/bin/python scripts/make_lerobot_fixture.py --data data/mw50-loop

The episodes: a success and a failure of drawer-open-v3 and of button-press-v3 from a
vlc-datagen dataset, every stored frame (96 px, camera corner, a frame every 2 env steps).
"""

from __future__ import annotations

import argparse
import pathlib
import shutil
import sys

import numpy as np

OUT = pathlib.Path(__file__).resolve().parents[1] / "tests/trainer/lerobot/data/metaworld-v30"
EPISODES = ("drawer-open-v3/expert-00000", "drawer-open-v3/noisy-0.7-00000",
            "button-press-v3/expert-00000", "button-press-v3/noisy-0.7-00002")  # fmt: skip
FPS = 40  # Meta-World steps at 80 Hz (frame_skip 5 x 2.5 ms); a frame every 2 steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=pathlib.Path, required=True, help="a vlc-datagen dataset holding EPISODES")
    parser.add_argument("--out", type=pathlib.Path, default=OUT)
    parser.add_argument(
        "--episodes", nargs="+", default=EPISODES, help="episode ids of --data (default: the fixture's)"
    )
    args = parser.parse_args()
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from vlc_trainer.data import Dataset

    data = Dataset(args.data)
    size = data.render.width
    features = {
        f"observation.images.{data.render.camera}": {
            "dtype": "video",
            "shape": (size, size, 3),
            "names": ["height", "width", "channels"],
        },  # fmt: skip
        "observation.state": {"dtype": "float32", "shape": (3,), "names": ["x", "y", "z"]},  # the hand (mocap)
        "action": {"dtype": "float32", "shape": (4,), "names": ["dx", "dy", "dz", "grip"]},
        "next.success": {"dtype": "bool", "shape": (1,), "names": None},
    }
    shutil.rmtree(args.out, ignore_errors=True)
    made = LeRobotDataset.create("vlc/metaworld-v30", fps=FPS, features=features, root=args.out, use_videos=True,
                                 image_writer_threads=0)  # fmt: skip
    for episode_id in args.episodes:
        episode = data.load(data[episode_id])
        for frame, step in zip(episode.frames, episode.frame_steps, strict=True):
            made.add_frame({
                f"observation.images.{data.render.camera}": frame,
                "observation.state": episode.states["mocap_pos"][step].reshape(3).astype(np.float32),
                "action": episode.actions[min(step, len(episode.actions) - 1)].astype(np.float32),
                "next.success": np.array([bool(episode.success[step])]),
                "task": episode.record.caption,
            })  # fmt: skip
        made.save_episode()
    made.finalize()
    shutil.rmtree(args.out / "images", ignore_errors=True)  # LeRobot's empty scratch folder
    print(f"{args.out}: {len(args.episodes)} episodes, {sum(p.stat().st_size for p in args.out.rglob('*') if p.is_file())} bytes",
          file=sys.stderr)  # fmt: skip


if __name__ == "__main__":
    main()
