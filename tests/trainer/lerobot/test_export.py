"""vlc-datagen --lerobot-out: the tiny real dataset as a LeRobot dataset, read back, laid out as LeRobot writes."""

import json
import pathlib

import numpy as np
import pyarrow.parquet as pq
import pytest

from vlc_trainer.data import Dataset
from vlc_trainer.datagen.cli import main
from vlc_trainer.lerobot.dataset import LeRobotDataset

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
    assert [(e.task, e.length, e.success) for e in data] == [(r.caption, r.n_frames, r.success) for r in records]
    camera = "observation.images.corner"
    assert data.cameras == [camera]
    gaps = []
    for episode, record in zip(data, records, strict=True):
        original = source.load(record).frames  # (F, 32, 32, 3), lossless
        decoded = data.frames(episode, camera)
        assert decoded.shape == original.shape
        gaps.append(np.abs(decoded.astype(int) - original.astype(int)).mean())
    assert max(gaps) < 6.0, gaps  # AV1 at LeRobot's crf 30: a few levels of 255 per pixel at 32 px
    table = pq.read_table(pathlib.Path(summary["out"]) / "data/chunk-000/file-000.parquet").to_pydict()
    first = source.load(records[0])
    n = records[0].n_frames
    np.testing.assert_allclose(table["action"][0], first.actions[0], rtol=1e-6)
    np.testing.assert_allclose(table["next.reward"][: n - 1], first.rewards[first.frame_steps[: n - 1]], rtol=1e-6)
    assert table["index"] == list(range(sum(r.n_frames for r in records)))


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


def test_an_existing_directory_is_refused_before_any_work(dataset_copy, tiny_args, tmp_path):
    (tmp_path / "taken").mkdir()
    with pytest.raises(ValueError, match="exists: the export writes a new directory"):
        tiny_args(dataset_copy, lerobot_out=tmp_path / "taken")
