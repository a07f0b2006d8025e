"""vlc-train and vlc-features on LeRobot datasets: LeRobot's own (recorded frames) and vlc-datagen's export."""

import json
import pathlib
import shutil

import numpy as np
import pytest

from vlc_client.render_spec import RECORDED
from vlc_service import checkpoint
from vlc_service.model import ModelConfig
from vlc_trainer import features_cli
from vlc_trainer.data import Dataset, DatasetError
from vlc_trainer.lerobot.dataset import LeRobotDataset
from vlc_trainer.lerobot.export import export
from vlc_trainer.lerobot.importer import open_dataset
from vlc_trainer.train import Args, main

LEROBOT_MADE = pathlib.Path(__file__).parent / "data" / "metaworld-v30"


def train_args(data, out, **overrides):
    base = dict(data=(data,), out=out, tasks="all", steps=2, captions_per_batch=2, failures_per_batch=2, eval_every=2,
                val_fraction=0.3, model=ModelConfig.tiny(), progress=False, seed=0)  # fmt: skip
    return Args(**{**base, **overrides})


@pytest.fixture
def lerobot_made(tmp_path):
    return shutil.copytree(LEROBOT_MADE, tmp_path / "metaworld-v30")


def test_a_lerobot_dataset_trains_a_critic_of_its_task_strings(lerobot_made, tmp_path):
    main(train_args(lerobot_made, tmp_path / "run"))
    config = checkpoint.read_config(tmp_path / "run" / "best")
    assert config.captions == ("Open a drawer", "Press a button")
    assert config.render.camera == RECORDED and config.render.width == 96  # its frames, never rendered here
    imported = Dataset(lerobot_made / "vlc" / "import-corner-96px")
    assert [(r.caption, r.policy, r.success, r.n_frames) for r in imported] == [
        ("Open a drawer", "lerobot", True, 45), ("Open a drawer", "lerobot", False, 101),
        ("Press a button", "lerobot", True, 31), ("Press a button", "lerobot", False, 101)]  # fmt: skip
    source = LeRobotDataset(lerobot_made)
    first = source.episodes[0]
    np.testing.assert_array_equal(
        imported.load(imported.records[0]).frames, source.frames(first, "observation.images.corner")
    )  # fmt: skip (96 px: as decoded)


def test_vlc_features_imports_at_the_size_it_is_asked_and_vlc_train_reads_that_import(lerobot_made, tmp_path):
    summary = features_cli.main(features_cli.Args(data=(lerobot_made,), lerobot_size=32, progress=False))
    built = summary[str(lerobot_made)]
    assert built["dataset"] == str(lerobot_made / "vlc" / "import-corner-32px") and built["computed"] == 4
    main(train_args(lerobot_made, tmp_path / "run", model=ModelConfig(image_encoder="efficientnet-lite0",
                    text_encoder="hashed", text_dim=16, width=32, heads=2)))  # fmt: skip
    assert checkpoint.read_config(tmp_path / "run" / "best").render.width == 32  # the one import there is
    open_dataset(lerobot_made, size=48)  # a second import: now the choice must be said
    with pytest.raises(DatasetError, match="has several imports"):
        open_dataset(lerobot_made)


def test_an_exported_dataset_comes_back_with_its_tasks_policies_and_render_spec(dataset_copy, tmp_path):
    source = Dataset(dataset_copy)
    export(source, tmp_path / "lerobot", progress=False)
    back = open_dataset(tmp_path / "lerobot")
    assert back.render == source.render
    assert [(r.task, r.policy, r.caption, r.success) for r in back] == [
        (r.task, r.policy, r.caption, r.success) for r in source]  # fmt: skip
    assert all(b.n_frames <= r.n_frames for b, r in zip(back, source, strict=True))  # at the stride's steps
    main(train_args(tmp_path / "lerobot", tmp_path / "run", tasks="reach-v3,drawer-open-v3"))
    assert checkpoint.read_config(tmp_path / "run" / "best").tasks == ("drawer-open-v3", "reach-v3")


def test_episodes_of_unknown_outcome_are_left_out_and_none_left_is_an_error(lerobot_made):
    info = json.loads((lerobot_made / "meta/info.json").read_text())
    del info["features"]["next.success"]  # the dataset no longer says which episodes succeeded
    (lerobot_made / "meta/info.json").write_text(json.dumps(info))
    with pytest.raises(DatasetError, match="no episode with a known outcome to import"):
        open_dataset(lerobot_made)


def test_a_stopped_import_is_finished_on_the_next_read(lerobot_made):
    first = open_dataset(lerobot_made)
    marker = first.root / "import-complete.json"
    assert json.loads(marker.read_text()) == {"episodes": 4, "imported": 4, "unknown_outcome": 0}
    marker.unlink()  # as if stopped before the end: episode 3's file never written
    (first.root / first.records[3].file).unlink()
    again = open_dataset(lerobot_made)
    assert len(again) == 4 and marker.is_file()
    assert again.load(again.records[3]).frames.shape == (101, 96, 96, 3)
