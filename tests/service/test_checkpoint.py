"""Checkpoint round trip: config.json + model.safetensors, version from the weights, no pickle."""

import hashlib
import json
import pickle

import pytest
import torch

from vlc_client.render_spec import RenderSpec
from vlc_service import checkpoint
from vlc_service.model import Critic, ModelConfig


@pytest.fixture
def saved(tmp_path):
    torch.manual_seed(0)
    model = Critic(ModelConfig.tiny()).eval()
    version = checkpoint.save(
        tmp_path / "ckpt", model, extra={"render": {"camera": "corner", "width": 32, "height": 32}}
    )
    return model, version, tmp_path / "ckpt"


def test_round_trip_gives_the_same_scores(saved):
    model, version, path = saved
    loaded, config = checkpoint.load(path)
    videos, captions = model.fake_batch(2)
    with torch.no_grad():
        torch.testing.assert_close(loaded(videos, captions), model(videos, captions))
    assert config.version == version and config.render == RenderSpec(camera="corner", width=32, height=32)
    assert (
        json.loads((path / "config.json").read_text())["render"] == RenderSpec(width=32, height=32).to_dict()
    )  # written whole
    assert sorted(p.name for p in path.iterdir()) == ["config.json", "model.safetensors"]


def test_version_is_derived_from_the_weights(saved):
    model, version, path = saved
    digest = hashlib.sha256((path / "model.safetensors").read_bytes()).hexdigest()
    assert version == "vlc-" + digest[:12]
    assert (
        checkpoint.save(path.parent / "again", model, extra={"render": {"width": 32, "height": 32}}) == version
    )  # same weights, same version
    with torch.no_grad():
        model.head.bias += 1
    assert checkpoint.save(path.parent / "changed", model, extra={"render": {"width": 32, "height": 32}}) != version


def test_tampered_weights_are_rejected(saved):
    _, _, path = saved
    weights = path / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:-8] + b"\0" * 8)
    with pytest.raises(checkpoint.CheckpointError, match="does not match its config"):
        checkpoint.load(path)


def test_a_pickle_is_never_loaded(saved, tmp_path):
    _, _, path = saved
    (path / "model.safetensors").write_bytes(pickle.dumps({"head.bias": torch.zeros(1)}))
    config = json.loads((path / "config.json").read_text())
    config.pop("version")
    (path / "config.json").write_text(json.dumps(config))
    with pytest.raises(checkpoint.CheckpointError, match="not a valid safetensors file"):
        checkpoint.load(path)


def test_config_that_does_not_fit_the_weights(saved):
    _, _, path = saved
    config = json.loads((path / "config.json").read_text())
    config["model"]["width"] = 64
    (path / "config.json").write_text(json.dumps(config))
    with pytest.raises(checkpoint.CheckpointError, match="does not fit its config"):
        checkpoint.load(path)
    with pytest.raises(checkpoint.CheckpointError, match="is not a checkpoint"):
        checkpoint.load(path.parent / "nothing-here")


TOWER = dict(image_encoder="efficientnet-lite0", text_encoder="hashed", text_dim=16, width=32, heads=2)


def test_a_tower_checkpoint_records_its_tower_and_keeps_its_weights_out(tmp_path):
    model = Critic(ModelConfig(**TOWER)).eval()
    checkpoint.save(tmp_path / "ckpt", model, extra={"render": {"width": 32, "height": 32}})
    config = checkpoint.read_config(tmp_path / "ckpt")
    assert config.tower == {"name": "efficientnet-lite0", "sha256": model.tower.identity()["sha256"]}
    assert (tmp_path / "ckpt" / checkpoint.WEIGHTS_FILE).stat().st_size < 1_000_000  # not the 18.8 MB tower
    loaded, _ = checkpoint.load(tmp_path / "ckpt")
    videos, captions = model.fake_batch(1)
    with torch.no_grad():
        torch.testing.assert_close(loaded(videos, captions), model(videos, captions))


@pytest.mark.parametrize(
    "tower, reason",
    [({"name": "efficientnet-lite0", "sha256": "0" * 64}, "trained on the tower efficientnet-lite0 sha256 000000"),
     (None, "does not record the tower")],
)  # fmt: skip
def test_a_head_trained_on_another_tower_is_refused(tmp_path, tower, reason):
    checkpoint.save(tmp_path / "ckpt", Critic(ModelConfig(**TOWER)), extra={"render": {"width": 32, "height": 32}})
    path = tmp_path / "ckpt" / checkpoint.CONFIG_FILE
    config = json.loads(path.read_text())
    config["tower"] = tower
    path.write_text(json.dumps(config))
    with pytest.raises(checkpoint.CheckpointError, match=reason):
        checkpoint.load(tmp_path / "ckpt")


def minilm_critic():
    torch.manual_seed(0)
    return Critic(ModelConfig(cnn_channels=(8,), width=32, heads=2)).eval()  # frozen MiniLM text


def test_a_frozen_minilm_checkpoint_carries_minilm_embeddings_of_its_captions(tmp_path):
    from vlc_client.tasks import CAPTIONS
    from vlc_service.model.encoders import FrozenMiniLM

    checkpoint.save(
        tmp_path / "ck",
        minilm_critic(),
        extra={"captions": ["Open the blue drawer"], "render": {"width": 32, "height": 32}},
    )
    table = checkpoint.read_caption_table(tmp_path / "ck")
    assert set(table) == {"Open the blue drawer", *CAPTIONS.values()}
    fresh = FrozenMiniLM()  # its own cache: these are computed now, not read back
    captions = ["Open the blue drawer", CAPTIONS["reach-v3"]]
    torch.testing.assert_close(torch.stack([table[c] for c in captions]), fresh(captions), atol=1e-6, rtol=0)


def test_a_table_from_another_minilm_version_is_ignored(tmp_path, monkeypatch):
    checkpoint.save(tmp_path / "ck", minilm_critic(), extra={"render": {"width": 32, "height": 32}})
    assert checkpoint.read_caption_table(tmp_path / "ck")
    monkeypatch.setattr(checkpoint, "minilm_version", lambda: "99.0")
    assert checkpoint.read_caption_table(tmp_path / "ck") == {}
    (tmp_path / "ck" / checkpoint.CAPTIONS_FILE).write_bytes(b"not safetensors")
    assert checkpoint.read_caption_table(tmp_path / "ck") == {}
    loaded, _ = checkpoint.load(tmp_path / "ck")  # a bad table never stops the checkpoint loading
    assert loaded.encode_text(["Reach a goal position"]).shape == (1, 32)


@pytest.mark.slow  # loads MiniLM itself (15 s)
def test_known_captions_are_served_without_loading_minilm(tmp_path):
    """In a fresh process: a table caption leaves MiniLM unloaded and scores as live MiniLM does."""
    import subprocess
    import sys

    from vlc_client.tasks import CAPTIONS

    model = minilm_critic()
    checkpoint.save(tmp_path / "ck", model, extra={"render": {"width": 32, "height": 32}})
    caption = CAPTIONS["drawer-open-v3"]
    with torch.no_grad():
        live = model.encode_text([caption])[0].tolist()  # (32,), through MiniLM itself
    script = f"""
import json, torch
from vlc_service import checkpoint
from vlc_service.model.encoders import minilm
model, _ = checkpoint.load({str(tmp_path / "ck")!r})
with torch.no_grad():
    tokens = model.encode_text([{caption!r}])[0].tolist()
first = minilm().loaded
model.encode_text(["a caption in no table"])
print(json.dumps({{"tokens": tokens, "loaded_for_table_caption": first, "loaded_for_new": minilm().loaded}}))
"""
    out = json.loads(subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True).stdout)
    assert out["loaded_for_table_caption"] is False and out["loaded_for_new"] is True
    torch.testing.assert_close(torch.tensor(out["tokens"]), torch.tensor(live), atol=1e-5, rtol=0)


def test_a_bad_render_spec_is_refused_when_saved_and_when_read(tmp_path):
    model = Critic(ModelConfig.tiny())
    with pytest.raises(ValueError, match="unknown camera"):
        checkpoint.save(tmp_path / "bad", model, extra={"render": {"camera": "sideways"}})
    checkpoint.save(tmp_path / "ckpt", model, extra={"render": {"camera": "corner", "width": 32, "height": 32}})
    config = json.loads((tmp_path / "ckpt" / "config.json").read_text())
    config["render"]["width"] = 4
    (tmp_path / "ckpt" / "config.json").write_text(json.dumps(config))
    with pytest.raises(checkpoint.CheckpointError, match="bad render spec: bad resolution"):
        checkpoint.load(tmp_path / "ckpt")


def test_the_typed_config_reads_and_writes_the_shipped_files_and_names_what_is_wrong(tmp_path):
    import pathlib

    models = pathlib.Path(__file__).resolve().parents[2] / "models"
    for name in ("vlc-mw50", "vlc-mw40"):
        raw = json.loads((models / name / "config.json").read_text())
        checkpoint.read_config(models / name).write(tmp_path)
        assert json.loads((tmp_path / "config.json").read_text()) == raw  # written back as make model wrote it
    # vlc-mw50's config.json as shipped before the render spec owned the frame size (commit 2f29a3c)
    older = (pathlib.Path(__file__).parent / "data" / "config-mw50-before-render-owner.json").read_text()
    raw = json.loads(older)
    checkpoint.CheckpointConfig.from_json(older).write(tmp_path)
    written = json.loads((tmp_path / "config.json").read_text())
    assert raw["model"].pop("input_norm") is False  # a retired field, at its only value
    assert raw["model"].pop("image_size") == raw["render"]["width"]  # the size, now the render spec's alone
    assert written == raw  # every other field, as it was written
    with pytest.raises(checkpoint.CheckpointError, match=r"x.json: unknown field\(s\) \['trainer'\]"):
        checkpoint.CheckpointConfig.from_dict({**raw, "trainer": {}}, where="x.json")
    with pytest.raises(checkpoint.CheckpointError, match="has no 'model' section"):
        checkpoint.CheckpointConfig.from_json('{"version": "vlc-0"}')
    with pytest.raises(checkpoint.CheckpointError, match="is not JSON"):
        checkpoint.CheckpointConfig.from_json("{")


def test_the_render_spec_is_the_one_owner_of_the_frame_size(tmp_path):
    """A checkpoint without its render spec is refused (the model itself takes any size); an older
    file's own model.image_size must agree with its spec, and is dropped when written again."""
    model = Critic(ModelConfig.tiny())
    with pytest.raises(checkpoint.CheckpointError, match="no 'render' section"):
        checkpoint.save(tmp_path / "bare", model)
    checkpoint.save(tmp_path / "ckpt", model, extra={"render": {"width": 32, "height": 32}})
    path = tmp_path / "ckpt" / "config.json"
    older = json.loads(path.read_text())
    older["model"]["image_size"] = 32
    path.write_text(json.dumps(older))
    config = checkpoint.read_config(tmp_path / "ckpt")
    assert config.render.width == 32 and "image_size" not in config.to_dict()["model"]
    older["model"]["image_size"] = 96
    path.write_text(json.dumps(older))
    with pytest.raises(checkpoint.CheckpointError, match="trained on 96x96 frames, its render spec makes 32x32"):
        checkpoint.read_config(tmp_path / "ckpt")
    older["model"].pop("image_size")
    older["render"].update(width=32, height=48)
    path.write_text(json.dumps(older))
    with pytest.raises(checkpoint.CheckpointError, match="takes square frames"):
        checkpoint.read_config(tmp_path / "ckpt")
