"""vlc-datagen --lerobot-out: the tiny real dataset as a LeRobot dataset, read back, laid out as LeRobot writes."""

import json
import pathlib

import numpy as np
import pyarrow.parquet as pq
import pytest

from vlc_trainer.data import Dataset
from vlc_trainer.datagen.cli import main
from vlc_trainer.lerobot.dataset import LeRobotDataset
from vlc_trainer.lerobot.export import evenly_spaced

LEROBOT_MADE = pathlib.Path(__file__).parent / "data" / "metaworld-v30"  # written by LeRobot's own API


@pytest.fixture
def exported(dataset_copy, tiny_args, tmp_path):
    summary = main(tiny_args(dataset_copy, lerobot_out=tmp_path / "lerobot"))  # complete: only exports
    assert summary["written"] == 0
    return Dataset(dataset_copy), LeRobotDataset(tmp_path / "lerobot"), summary["lerobot"]


def test_every_episode_reads_back_with_its_caption_outcome_and_frames(exported):
    source, data, summary = exported
    records = list(source)
    assert summary["episodes"] == len(data) == len(records) == 6 and summary["fps"] == 40
    kept = [evenly_spaced(source.load(r).frame_steps, 2) for r in records]  # LeRobot's frames are evenly spaced
    assert [(e.task, e.length, e.success) for e in data] == [(r.caption, len(k), r.success)
                                                             for r, k in zip(records, kept, strict=True)]  # fmt: skip
    camera = "observation.images.corner"
    assert data.cameras == [camera]
    gaps = []
    for episode, record, frames in zip(data, records, kept, strict=True):
        original = source.load(record).frames[frames]  # (F, 32, 32, 3), lossless
        decoded = data.frames(episode, camera)
        assert decoded.shape == original.shape
        gaps.append(np.abs(decoded.astype(int) - original.astype(int)).mean())
    assert max(gaps) < 6.0, gaps  # AV1 at LeRobot's crf 30: a few levels of 255 per pixel at 32 px
    table = pq.read_table(pathlib.Path(summary["out"]) / "data/chunk-000/file-000.parquet").to_pydict()
    first = source.load(records[0])
    steps = first.frame_steps[kept[0]][:-1]  # every frame's step but the last's (it has no action after it)
    np.testing.assert_allclose(table["action"][0], first.actions[0], rtol=1e-6)
    np.testing.assert_allclose(table["next.reward"][: len(steps)], first.rewards[steps], rtol=1e-6)
    assert table["index"] == list(range(sum(map(len, kept))))


def test_frames_stand_at_even_steps_and_the_last_frame_is_always_kept():
    np.testing.assert_array_equal(evenly_spaced(np.array([0, 2, 4, 5]), 2), [0, 1, 2, 3])  # odd end kept
    np.testing.assert_array_equal(evenly_spaced(np.array([0, 1, 2, 3, 4, 5, 6]), 2), [0, 2, 4, 6])  # a finer stride
    np.testing.assert_array_equal(evenly_spaced(np.array([0, 1, 2, 3]), 2), [0, 2, 3])


def test_the_layout_is_the_one_lerobot_writes(exported):
    _, data, summary = exported
    out, made = pathlib.Path(summary["out"]), LEROBOT_MADE
    info, made_info = (json.loads((d / "meta/info.json").read_text()) for d in (out, made))
    assert set(made_info) <= set(info) and info["codebase_version"] == made_info["codebase_version"] == "v3.0"
    assert info["vlc"]["render"]["width"] == 32  # and where the frames came from
    for name in ("data/chunk-000/file-000.parquet", "meta/episodes/chunk-000/file-000.parquet"):
        ours, theirs = pq.read_schema(out / name), pq.read_schema(made / name)
        shared = {n for n in theirs.names if not n.startswith("stats/")}
        assert shared <= set(ours.names), shared - set(ours.names)
        assert all(ours.field(n).type == theirs.field(n).type for n in shared)
    assert pq.read_schema(out / "meta/tasks.parquet").names == pq.read_schema(made / "meta/tasks.parquet").names
    stats, made_stats = (json.loads((d / "meta/stats.json").read_text()) for d in (out, made))
    assert set(made_stats) <= set(stats)  # every feature LeRobot's writer gives statistics to
    camera = "observation.images.corner"
    assert np.array(stats[camera]["mean"]).shape == np.array(made_stats[camera]["mean"]).shape == (3, 1, 1)
    assert stats["action"]["count"] == [summary["frames"]]


def test_an_existing_directory_is_refused_before_any_work(dataset_copy, tiny_args, tmp_path):
    (tmp_path / "taken").mkdir()
    with pytest.raises(ValueError, match="exists: the export writes a new directory"):
        tiny_args(dataset_copy, lerobot_out=tmp_path / "taken")
