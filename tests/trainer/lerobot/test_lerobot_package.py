"""The round trip with LeRobot itself (0.4.4, in .lerobot/: `make install-lerobot`, which `make
test-all` runs): LeRobot's writer makes a dataset of Meta-World episodes that the project reads,
and LeRobot's loader reads the project's export, frames included."""

import os
import pathlib
import re
import subprocess
import sys

import numpy as np
import pytest

from vlc_trainer.data import Dataset
from vlc_trainer.datagen.cli import main as datagen
from vlc_trainer.lerobot.dataset import LeRobotDataset

ROOT = pathlib.Path(__file__).resolve().parents[3]
SIDE = ROOT / ".lerobot"
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        not (SIDE / "lerobot").is_dir(), reason="needs LeRobot in .lerobot/: run `make install-lerobot`"
    ),
]


def with_lerobot(*argv):
    env = {**os.environ, "PYTHONPATH": str(SIDE), "MUJOCO_GL": "egl"}
    return subprocess.run([sys.executable, *map(str, argv)], capture_output=True, text=True, timeout=280, env=env)


def test_a_dataset_lerobot_writes_reads_back_episode_for_episode(dataset_copy, tmp_path):
    source = Dataset(dataset_copy)
    ids = [r.id for r in source]
    done = with_lerobot(ROOT / "scripts/make_lerobot_fixture.py", "--data", dataset_copy, "--out", tmp_path / "made",
                        "--episodes", *ids)  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    made = LeRobotDataset(tmp_path / "made")
    assert [(e.task, e.success) for e in made] == [(r.caption, r.success) for r in source]
    for episode, record in zip(made, source, strict=True):
        original = source.load(record).frames  # every stored frame, as LeRobot's add_frame took them
        decoded = made.frames(episode, made.camera(None))
        assert decoded.shape == original.shape
        assert np.abs(decoded.astype(int) - original.astype(int)).mean() < 6.0  # AV1 at LeRobot's default crf 30


def test_lerobot_reads_the_export_and_decodes_its_frames_as_the_project_does(dataset_copy, tiny_args, tmp_path):
    datagen(tiny_args(dataset_copy, lerobot_out=tmp_path / "export"))
    done = with_lerobot(ROOT / "scripts/lerobot_reads_export.py", tmp_path / "export")
    assert done.returncode == 0, done.stderr[-2000:]
    assert re.search(r": 6 episodes, \d+ frames, 2 tasks, 40.0 fps", done.stdout), done.stdout
    gap = re.search(r"max \|diff\| ([0-9.]+)/255", done.stdout)
    assert gap and float(gap.group(1)) <= 1.0, done.stdout  # the same decoded pixels, give or take rounding
