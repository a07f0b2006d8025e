"""vlc-eval end to end: a tiny trained critic on a tiny shared-scene dataset, and the metrics."""

import json

import numpy as np
import pytest
import torch

from vlc_service import checkpoint
from vlc_service.model import Critic, ModelConfig
from vlc_trainer.datagen.cli import main as datagen
from vlc_trainer.eval import Args, main
from vlc_trainer.metrics import motion, perturb, spearman, strict_auc


@pytest.fixture(scope="module")
def eval_data(tmp_path_factory, tiny_args):
    out = tmp_path_factory.mktemp("eval") / "d"
    # Two scenes of two tasks; each scene: one expert episode and three noisy ones.
    datagen(
        tiny_args(out, tasks="reach-v3,push-v3", scenes=2, successes=2, failures=6, stopped=0, seed=7, max_steps=80)
    )
    return out


def test_eval_writes_its_table(eval_data, tmp_path):
    torch.manual_seed(0)
    checkpoint.save(tmp_path / "ckpt", Critic(ModelConfig.tiny()), extra={"render": {"width": 32, "height": 32}})
    summary = main(Args(checkpoint=tmp_path / "ckpt", data=eval_data, out=tmp_path / "ev", progress=False))
    assert summary["tasks"] == 2 and summary["episodes"] == 16
    assert set(summary["per_task"]) == {"reach-v3", "push-v3"}
    assert summary["confusable"] == {}  # push-back is not in the data
    for key in ("selection", "selection_motion", "robust", "auc"):
        value = summary["mean"][key]
        assert np.isnan(value) or 0.0 <= value <= 1.0, key
    for key in ("voc_success", "voc_failure", "reward_alignment"):
        value = summary["mean"][key]
        assert np.isnan(value) or -1.0 <= value <= 1.0, key
    low, high = summary["ci95"]["selection"]
    assert np.isnan(summary["mean"]["selection"]) or low <= summary["mean"]["selection"] <= high
    assert not np.isnan(summary["mean"]["reward_alignment"])  # noisy episodes and their dense rewards
    assert json.loads((tmp_path / "ev" / "eval.json").read_text())["version"] == summary["version"]
    assert "| selection, 1 success vs ≤5 failures" in (tmp_path / "ev" / "eval.md").read_text()


def test_a_tower_checkpoint_is_scored_from_cached_features_as_from_frames(eval_data, tmp_path):
    import shutil

    torch.manual_seed(0)
    config = ModelConfig(image_encoder="efficientnet-lite0", text_encoder="hashed", text_dim=16,
                         width=32, heads=2)  # fmt: skip
    checkpoint.save(tmp_path / "ckpt", Critic(config), extra={"render": {"width": 32, "height": 32}})
    data = tmp_path / "data"
    shutil.copytree(eval_data, data)
    summary = main(Args(checkpoint=tmp_path / "ckpt", data=data, progress=False))
    assert any((data / "features").iterdir())  # the eval set's tower cache, built on first use
    critic, _ = checkpoint.load(tmp_path / "ckpt")
    from vlc_trainer.clips import FrameStore
    from vlc_trainer.data import Dataset
    from vlc_trainer.eval import Scorer
    from vlc_trainer.features import FeatureStore, build_caches

    dataset = Dataset(data)
    pairs = [(dataset, r) for r in dataset]
    cached = Scorer(critic, FrameStore(pairs), FeatureStore(pairs, build_caches(critic, pairs, progress=False)))
    fresh = Scorer(critic, FrameStore(pairs))
    record = dataset.records[0]
    np.testing.assert_allclose(cached.per_step(record), fresh.per_step(record), atol=2e-2)
    assert summary["episodes"] == 16


def test_bootstrap_interval_by_hand():
    from vlc_trainer.metrics import bootstrap_ci

    rng = np.random.default_rng(0)
    assert bootstrap_ci([[1.0, 1.0], [0.0, 0.0]], rng) == (0.5, 0.5)  # no spread within tasks
    low, high = bootstrap_ci([[0.0, 1.0] * 20], rng)
    assert 0.3 < low < 0.5 < high < 0.7
    assert np.isnan(bootstrap_ci([[], [float("nan")]], rng)[0])


def test_eval_refuses_data_of_another_size(eval_data, tmp_path):
    checkpoint.save(
        tmp_path / "ckpt",
        Critic(ModelConfig(text_encoder="hashed", text_dim=16, width=32, heads=2)),
        extra={"render": {"width": 96, "height": 96}},
    )
    with pytest.raises(Exception, match="32x32 frames; the model takes 96x96"):
        main(Args(checkpoint=tmp_path / "ckpt", data=eval_data, progress=False))


def test_metrics_by_hand():
    assert strict_auc(np.array([2.0, 3.0]), np.array([1.0, 2.0])) == pytest.approx(3 / 4)  # the tie counts against
    assert spearman(np.arange(5), np.array([1, 2, 3, 4, 10])) == pytest.approx(1.0)
    assert spearman(np.arange(5), -np.arange(5)) == pytest.approx(-1.0)
    still = np.zeros((4, 8, 8, 3), np.uint8)
    moving = still.copy()
    moving[2:] = 255
    assert motion(still) == 0.0 < motion(moving)
    dark = perturb(np.full((2, 4, 4, 3), 200, np.uint8), np.random.default_rng(0))
    assert dark.dtype == np.uint8 and 120 <= dark.mean() <= 200 * 0.6 + 51


def test_cli_names_a_missing_checkpoint(tmp_path):
    import pathlib
    import subprocess
    import sys

    exe = pathlib.Path(sys.executable).with_name("vlc-eval")
    done = subprocess.run([str(exe), "--checkpoint", str(tmp_path / "none"), "--data", str(tmp_path)],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert done.returncode == 2 and "is not a checkpoint" in done.stderr
