"""The frozen-tower feature cache on a real tiny dataset: equal to fresh features, keyed, resumable."""

import dataclasses
import json
import shutil

import numpy as np
import pytest
import torch

from vlc_service.model import Critic, ModelConfig
from vlc_trainer.data import Dataset
from vlc_trainer.features import FeatureCache, FeatureStore, build_caches, cache_spec, encode


def tower_critic(**overrides):
    torch.manual_seed(0)
    config = dict(image_encoder="efficientnet-lite0", text_encoder="hashed", text_dim=16, width=32,
                  heads=2)  # fmt: skip
    return Critic(ModelConfig(**{**config, **overrides})).eval()


@pytest.fixture
def data(dataset_copy):
    return Dataset(dataset_copy)


def test_cached_features_equal_freshly_computed_ones(data):
    critic = tower_critic()
    pairs = [(data, r) for r in data]
    store = FeatureStore(pairs, build_caches(critic, pairs, progress=False))
    for record in data:
        frames = data.load(record).frames
        with torch.no_grad():
            fresh = critic.encode_frozen(torch.from_numpy(frames)).numpy()  # (F, 1280) float32
        cached = store.clip(record, np.arange(record.n_frames))
        assert cached.dtype == np.float16 and cached.shape == fresh.shape
        np.testing.assert_allclose(cached.astype(np.float32), fresh, rtol=1e-2, atol=1e-2)
        np.testing.assert_array_equal(store.steps(record), data.load(record).frame_steps)


def test_the_cache_is_rebuilt_when_the_tower_or_the_render_changes(data):
    critic = tower_critic()
    render = data.render
    base = FeatureCache(data, cache_spec(critic, render))
    tuned = FeatureCache(data, cache_spec(tower_critic(tower_tune_blocks=1), render))
    other_render = FeatureCache(data, cache_spec(critic, dataclasses.replace(render, camera="topview")))
    other_weights = dict(cache_spec(critic, render), tower={"name": "efficientnet-lite0", "sha256": "0" * 64})
    roots = {base.root, tuned.root, other_render.root, FeatureCache(data, other_weights).root}
    assert len(roots) == 4  # each change is another directory: a stale cache is never read
    assert base.root.name.startswith("efficientnet-lite0-32px-cut0-v1-")  # the key caches had when views could be more
    records = list(data)
    assert base.build(critic, records, progress=False) == len(records)
    assert base.build(critic, records, progress=False) == 0  # complete: nothing recomputed
    assert other_render.missing(records) == records
    assert json.loads((base.root / "cache.json").read_text())["tower"]["name"] == "efficientnet-lite0"


def test_building_resumes_and_redoes_a_changed_episode(data):
    critic = tower_critic()
    records = list(data)
    cache = FeatureCache(data, cache_spec(critic, data.render))
    cache.build(critic, records[:2], progress=False)  # an interrupted build
    resumed = FeatureCache(data, cache.spec)
    assert resumed.missing(records) == records[2:]
    assert resumed.build(critic, records, progress=False) == len(records) - 2
    # An episode file replaced by another (its manifest sha256 changes): its features are redone.
    changed = [r if r is not records[0] else dataclasses.replace(r, sha256="f" * 64) for r in records]
    assert FeatureCache(data, cache.spec).missing(changed) == [changed[0]]


def test_the_tower_cache_of_a_cnn_is_refused(data):
    with pytest.raises(ValueError, match="no frozen part"):
        cache_spec(Critic(ModelConfig.tiny()), data.render)
    with pytest.raises(ValueError, match="no frozen part"):
        encode(Critic(ModelConfig.tiny()), np.zeros((1, 32, 32, 3), np.uint8))


def test_a_copied_dataset_keeps_its_cache(data, tmp_path):
    critic = tower_critic()
    records = list(data)
    FeatureCache(data, cache_spec(critic, data.render)).build(critic, records, progress=False)
    moved = tmp_path / "moved"
    shutil.copytree(data.root, moved)
    copy = Dataset(moved)
    assert FeatureCache(copy, cache_spec(critic, copy.render)).missing(list(copy)) == []


@pytest.mark.slow
def test_vlc_features_builds_ahead_what_vlc_train_then_finds(dataset_copy):
    import pathlib
    import subprocess
    import sys

    exe = str(pathlib.Path(sys.executable).with_name("vlc-features"))
    argv = [exe, "--data", str(dataset_copy), "--no-progress", "--threads", "1"]
    first = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stderr[-2000:]
    assert json.loads(first.stdout)[str(dataset_copy)]["computed"] == len(Dataset(dataset_copy))
    again = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert json.loads(again.stdout)[str(dataset_copy)]["computed"] == 0
    data = Dataset(dataset_copy)
    assert FeatureCache(data, cache_spec(tower_critic(), data.render)).missing(list(data)) == []
    bad = subprocess.run([exe, "--data", str(dataset_copy), "--image-encoder", "cnn"], capture_output=True,
                         text=True, timeout=120)  # fmt: skip
    assert bad.returncode == 2 and "efficientnet-lite0" in bad.stderr
