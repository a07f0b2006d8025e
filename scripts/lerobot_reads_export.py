"""LeRobot's own loader on a vlc-datagen export: its metadata, episodes and rows (docs/data.md).

LeRobot runs from .lerobot/ on top of the venv (`make install-lerobot`: its pins clash with
ours; it also installs the FFmpeg libraries its decoder, torchcodec, needs):

    make install-lerobot
    .venv/bin/vlc-datagen --out data/mw50-loop --lerobot-out /tmp/mw50-loop-lerobot   # resumes, then exports
    PYTHONPATH=.lerobot .venv/bin/python scripts/lerobot_reads_export.py /tmp/mw50-loop-lerobot

Then LeRobot's own `dataset[i]` decodes frames, which are compared with the project's reader's.
"""

import sys

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from vlc_trainer.lerobot.dataset import LeRobotDataset as OurReader


def main() -> None:
    root = sys.argv[1]
    data = LeRobotDataset("vlc/export", root=root, video_backend="torchcodec")
    meta = data.meta
    print(f"{root}: {meta.total_episodes} episodes, {meta.total_frames} frames, {len(meta.tasks)} tasks, "
          f"{meta.fps} fps, cameras {meta.video_keys}")  # fmt: skip
    stats = meta.stats or {}
    print("stats:", {k: tuple(getattr(v.get("mean"), "shape", ())) for k, v in stats.items()})
    row = data.hf_dataset[len(data.hf_dataset) // 2]
    print("a row:", {k: tuple(getattr(v, "shape", ())) for k, v in row.items()})
    episode = meta.episodes[len(meta.episodes) // 2]
    print("an episode:", {k: episode[k] for k in ("episode_index", "tasks", "length", "dataset_from_index")})
    ours = OurReader(root)
    camera = meta.video_keys[0]
    gaps = []
    for episode in ours.episodes[:: max(1, len(ours.episodes) // 20)]:  # 20 episodes across the dataset
        mine = ours.frames(episode, camera)  # (T, H, W, 3) uint8
        for t in (0, episode.length // 2, episode.length - 1):
            theirs = data[episode.first_row + t][camera].permute(1, 2, 0).numpy()  # (H, W, 3) float in [0, 1]
            gaps.append(np.abs(mine[t] / 255.0 - theirs).max())
    print(
        f"frames: LeRobot's decoder vs the project's reader, {len(gaps)} frames of 20 episodes: "
        f"max |diff| {max(gaps) * 255:.1f}/255, mean of the per-frame max {np.mean(gaps) * 255:.2f}/255"
    )


if __name__ == "__main__":
    main()
