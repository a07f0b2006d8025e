"""The reader the trainer uses, and its answers to damaged or lying datasets."""

import json

import numpy as np
import pytest

from vlc_trainer.data import Dataset, DatasetError, read_episode
from vlc_trainer.datagen.cli import plan


def rewrite_line(root, number, **changes):
    path = root / "manifest.jsonl"
    lines = path.read_text().splitlines()
    record = json.loads(lines[number])
    record.update(changes)
    lines[number] = json.dumps(record)
    path.write_text("\n".join(lines) + "\n")
    return record


def test_reader_api(tiny_dataset):
    data = Dataset(tiny_dataset)
    assert data.summary() == {
        "expert": {"episodes": 2, "successes": 2},
        "expert-stopped": {"episodes": 2, "successes": 0},
        "noisy-0.7": data.summary()["noisy-0.7"],
    }
    record = data["reach-v3/expert-00000"]
    episode = data.load(record, verify=True)
    assert episode.frames.dtype == np.uint8 and episode.frames.shape == (record.n_frames, 32, 32, 3)
    assert episode.actions.shape == (record.length, 4) and episode.rewards.shape == (record.length,)
    assert episode.states["qpos"].shape[0] == record.length + 1
    chosen = data.select(tasks=["reach-v3"], success=True)
    assert chosen == [r for r in data if r.task == "reach-v3" and r.success] and chosen
    assert data.select(policies=["expert-stopped"], success=True) == []
    with pytest.raises(KeyError, match="no episode 'nope'"):
        data["nope"]


def test_records_come_in_plan_order_whatever_order_workers_finished_in(tiny_dataset, dataset_copy, tiny_args):
    planned = [job.episode_id for job in plan(tiny_args(tiny_dataset))]
    assert [r.id for r in Dataset(tiny_dataset)] == planned
    path = dataset_copy / "manifest.jsonl"
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[::-1]) + "\n")  # as if the last episode had finished first
    assert [r.id for r in Dataset(dataset_copy)] == planned


def test_corrupted_episode_file_is_named(dataset_copy):
    data = Dataset(dataset_copy)
    record = data.records[0]
    path = dataset_copy / record.file
    path.write_bytes(path.read_bytes()[:200])
    with pytest.raises(DatasetError, match=f"corrupted episode file {path}"):
        data.load(record)
    with pytest.raises(DatasetError, match="does not match its manifest checksum"):
        data.load(record, verify=True)


def test_a_manifest_line_that_lies_about_its_file(dataset_copy):
    lied = rewrite_line(dataset_copy, 0, success=True, policy="expert-stopped")
    record = Dataset(dataset_copy)[lied["id"]]
    with pytest.raises(DatasetError, match=r"does not match its file .*policy is 'expert-stopped' in the manifest"):
        Dataset(dataset_copy).load(record)
    # Pointing at another episode's file is caught too.
    other = json.loads((dataset_copy / "manifest.jsonl").read_text().splitlines()[1])
    lied = rewrite_line(dataset_copy, 2, file=other["file"])
    with pytest.raises(DatasetError, match="does not match its file"):
        Dataset(dataset_copy).load(Dataset(dataset_copy)[lied["id"]])


def test_missing_file_and_bad_lines(dataset_copy):
    data = Dataset(dataset_copy)
    (dataset_copy / data.records[0].file).unlink()
    with pytest.raises(DatasetError, match="does not exist"):
        data.load(data.records[0])
    manifest = dataset_copy / "manifest.jsonl"
    lines = manifest.read_text().splitlines()
    manifest.write_text("\n".join([lines[0], "{not json", *lines[1:]]) + "\n")
    with pytest.raises(DatasetError, match="manifest.jsonl line 2 is not an episode record"):
        Dataset(dataset_copy)
    manifest.write_text(json.dumps({"id": "x"}) + "\n")
    with pytest.raises(DatasetError, match="line 1 .*lacks field"):
        Dataset(dataset_copy)


def test_not_a_dataset(tmp_path):
    with pytest.raises(DatasetError, match="is not a VLC dataset"):
        Dataset(tmp_path)
    (tmp_path / "dataset.json").write_text('{"format": "other"}')
    with pytest.raises(DatasetError, match="expected 'vlc-episodes'"):
        Dataset(tmp_path)


def test_the_render_spec_is_read_typed_once_and_a_bad_one_is_named(tiny_dataset, dataset_copy):
    from vlc_client.render_spec import RenderSpec

    assert Dataset(tiny_dataset).render == RenderSpec.from_dict(Dataset(tiny_dataset).info["render"])
    info = json.loads((dataset_copy / "dataset.json").read_text())
    info["render"]["camera"] = "sideways"
    (dataset_copy / "dataset.json").write_text(json.dumps(info))
    with pytest.raises(DatasetError, match=r"dataset.json: bad render spec: unknown camera 'sideways'"):
        _ = Dataset(dataset_copy).render
    del info["render"]
    (dataset_copy / "dataset.json").write_text(json.dumps(info))
    with pytest.raises(DatasetError, match=r"dataset.json has no render spec"):
        _ = Dataset(dataset_copy).render


def test_read_episode_without_a_manifest(tiny_dataset):
    record = Dataset(tiny_dataset).records[0]
    assert read_episode(tiny_dataset / record.file).record.content_fields() == record.content_fields()


def test_contact_sheet_has_a_row_per_episode(tiny_dataset):
    from vlc_trainer.data.preview import COLUMNS, contact_sheet

    sheet = contact_sheet(Dataset(tiny_dataset), max_episodes=4)
    assert sheet.size == (COLUMNS * 32, 4 * (14 + 32))
