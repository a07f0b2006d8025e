"""LeRobot's own loader on a vlc-datagen export: its metadata, episodes and rows (docs/data.md).

LeRobot runs from the side directory of scripts/make_lerobot_fixture.py (it cannot be installed
beside this project's pins):

    .venv/bin/vlc-datagen --out data/mw50-loop --lerobot-out /tmp/mw50-loop-lerobot   # resumes, then exports
    PYTHONPATH=/tmp/lerobot .venv/bin/python scripts/lerobot_reads_export.py /tmp/mw50-loop-lerobot
"""

import sys

from lerobot.datasets.lerobot_dataset import LeRobotDataset


def main() -> None:
    root = sys.argv[1]
    data = LeRobotDataset("vlc/export", root=root, video_backend="pyav")
    meta = data.meta
    print(f"{root}: {meta.total_episodes} episodes, {meta.total_frames} frames, {len(meta.tasks)} tasks, "
          f"{meta.fps} fps, cameras {meta.video_keys}")  # fmt: skip
    stats = meta.stats or {}
    print("stats:", {k: tuple(getattr(v.get("mean"), "shape", ())) for k, v in stats.items()})
    row = data.hf_dataset[len(data.hf_dataset) // 2]
    print("a row:", {k: tuple(getattr(v, "shape", ())) for k, v in row.items()})
    episode = meta.episodes[len(meta.episodes) // 2]
    print("an episode:", {k: episode[k] for k in ("episode_index", "tasks", "length", "dataset_from_index")})
    try:
        print("a frame:", {k: tuple(getattr(v, "shape", ())) for k, v in data[0].items()})
    except (
        AttributeError,
        OSError,
        RuntimeError,
    ) as err:  # torchvision >= 0.29 has no VideoReader; torchcodec needs FFmpeg
        print(f"a frame: LeRobot's decoder cannot run here: {type(err).__name__}: {err}")


if __name__ == "__main__":
    main()
