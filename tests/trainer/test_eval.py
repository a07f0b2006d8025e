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
    checkpoint.save(tmp_path / "ckpt", Critic(ModelConfig.tiny()))
    summary = main(Args(checkpoint=tmp_path / "ckpt", data=eval_data, out=tmp_path / "ev", progress=False))
    assert summary["tasks"] == 2 and summary["episodes"] == 16
    assert set(summary["per_task"]) == {"reach-v3", "push-v3"}
    assert summary["confusable"] == {}  # push-back is not in the data
    for key in ("selection", "selection_motion", "robust", "auc"):
        value = summary["mean"][key]
        assert np.isnan(value) or 0.0 <= value <= 1.0, key
    assert json.loads((tmp_path / "ev" / "eval.json").read_text())["version"] == summary["version"]
    assert "| selection, 1 success vs ≤5 failures" in (tmp_path / "ev" / "eval.md").read_text()


def test_eval_refuses_data_of_another_size(eval_data, tmp_path):
    checkpoint.save(tmp_path / "ckpt", Critic(ModelConfig(text_encoder="hashed", text_dim=16, width=32, heads=2)))
    with pytest.raises(Exception, match="32 px frames; the model takes 96"):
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
