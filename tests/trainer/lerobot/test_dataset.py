"""The LeRobot reader on a dataset LeRobot's own API wrote (data/metaworld-v30: scripts/make_lerobot_fixture.py)."""

import json
import pathlib
import shutil

import numpy as np
import pytest

from vlc_trainer.lerobot.dataset import LeRobotDataset, LeRobotError

FIXTURE = pathlib.Path(__file__).parent / "data" / "metaworld-v30"


def test_episodes_have_their_task_as_caption_and_next_success_as_outcome():
    data = LeRobotDataset(FIXTURE)
    assert data.cameras == ["observation.images.corner"] and data.fps == 40
    assert [(e.index, e.task, e.length, e.success) for e in data] == [
        (0, "Open a drawer", 45, True), (1, "Open a drawer", 101, False),
        (2, "Press a button", 31, True), (3, "Press a button", 101, False)]  # fmt: skip
    assert [e.first_row for e in data] == [0, 45, 146, 177]  # LeRobot's dataset-wide frame index


def test_each_episode_decodes_to_its_own_frames():
    data = LeRobotDataset(FIXTURE)
    videos = [data.frames(e, "observation.images.corner") for e in data]
    assert [v.shape for v in videos] == [(e.length, 96, 96, 3) for e in data]
    assert all(v.dtype == np.uint8 for v in videos)
    # Episodes follow one another in the same mp4: the first frame of each is its own scene
    # start, not the previous episode's last frame.
    for before, after in zip(videos, videos[1:], strict=False):
        assert np.abs(after[0].astype(int) - before[-1].astype(int)).mean() > np.abs(
            after[1].astype(int) - after[0].astype(int)).mean()  # fmt: skip


def test_bad_datasets_are_named(tmp_path):
    with pytest.raises(LeRobotError, match="is not a LeRobot dataset: it has no meta/info.json"):
        LeRobotDataset(tmp_path)
    old = shutil.copytree(FIXTURE, tmp_path / "old")
    info = json.loads((old / "meta/info.json").read_text())
    (old / "meta/info.json").write_text(json.dumps({**info, "codebase_version": "v2.1"}))
    with pytest.raises(LeRobotError, match="codebase_version 'v2.1'; this reader takes 'v3.0'"):
        LeRobotDataset(old)
    data = LeRobotDataset(FIXTURE)
    with pytest.raises(LeRobotError, match="has no camera 'observation.images.top'; it has observation.images.corner"):
        data.camera("observation.images.top")
    no_video = shutil.copytree(FIXTURE, tmp_path / "no-video")
    shutil.rmtree(no_video / "videos")
    with pytest.raises(LeRobotError, match="missing video file"):
        LeRobotDataset(no_video).frames(data.episodes[0], "observation.images.corner")
