"""Codec loss of the LeRobot test dataset: its decoded frames vs the vlc-datagen originals it was
made from, in pixels and in vlc-mw50's scores (docs/model.md, "Annotating a LeRobot dataset").

    .venv/bin/python scripts/lerobot_codec_loss.py   # needs data/mw50-loop (BENCHMARKS.md has its command)
"""

import numpy as np

from vlc_trainer.data import Dataset
from vlc_trainer.lerobot.dataset import LeRobotDataset
from vlc_trainer.score.critics import LocalCritic

# The fixture's episodes, in order (scripts/make_lerobot_fixture.py).
SOURCES = ("drawer-open-v3/expert-00000", "drawer-open-v3/noisy-0.7-00000",
           "button-press-v3/expert-00000", "button-press-v3/noisy-0.7-00002")  # fmt: skip


def main() -> None:
    source, decoded = Dataset("data/mw50-loop"), LeRobotDataset("tests/trainer/lerobot/data/metaworld-v30")
    critic = LocalCritic("models/vlc-mw50")
    pixel_gaps, score_gaps, reward_gaps, finals = [], [], [], []
    for episode, episode_id in zip(decoded, SOURCES, strict=True):
        original = source.load(source[episode_id]).frames  # (T, 96, 96, 3), lossless
        video = decoded.frames(episode, "observation.images.corner")  # (T, 96, 96, 3), through AV1
        pixel_gaps.append(np.abs(original.astype(int) - video.astype(int)).mean())
        a, b = critic.score(original, episode.task), critic.score(video, episode.task)  # (T,) each
        score_gaps.append(np.abs(a - b).max())
        reward_gaps.append(abs((a[-1] - a[0]) - (b[-1] - b[0])))
        finals.append(a[-1] - a[0])
        print(f"{episode_id}: pixels mean |diff| {pixel_gaps[-1]:.2f}/255, score max |diff| {score_gaps[-1]:.3f}, "
              f"final reward {a[-1] - a[0]:+.3f} lossless, {b[-1] - b[0]:+.3f} decoded")  # fmt: skip
    print(f"mean pixel |diff| {np.mean(pixel_gaps):.2f}/255; max score |diff| {max(score_gaps):.3f}; max final-reward "
          f"|diff| {max(reward_gaps):.3f} (final rewards span {min(finals):+.3f}..{max(finals):+.3f})")  # fmt: skip


if __name__ == "__main__":
    main()
