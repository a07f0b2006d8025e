"""CLIP towers from a local directory: tiny random CLIPs made by open_clip and by transformers,
saved in each library's own format (conftest.clip_dirs), loaded through the project's path."""

import json
import shutil

import numpy as np
import pytest
import torch

from vlc_service import checkpoint
from vlc_service.checkpoint_files import CheckpointError
from vlc_service.model import Critic, ModelConfig, window
from vlc_service.model.clip import ClipError, local_clip, weights_sha256

LIBRARIES = ("open_clip", "transformers")
CAPTIONS = ["open the door", "press the red button", "reach the goal"]


def config(path, **changes) -> ModelConfig:
    fields = dict(image_encoder="clip", text_encoder="clip", clip_path=str(path), width=32, heads=2)
    return ModelConfig(**{**fields, **changes})


def frames(n, size=48, seed=0) -> torch.Tensor:
    return torch.from_numpy(np.random.default_rng(seed).integers(0, 256, (n, size, size, 3), dtype=np.uint8))


def library_image_embedding(library, clip, pixels):
    if library == "open_clip":
        return clip.model.encode_image(pixels)
    return clip.model.get_image_features(pixel_values=pixels).pooler_output


def library_text_embedding(library, clip, captions):
    if library == "open_clip":
        return clip.model.encode_text(clip.tokenizer(captions))
    from transformers import AutoTokenizer

    batch = AutoTokenizer.from_pretrained(clip.path)(captions, padding=True, return_tensors="pt")
    return clip.model.get_text_features(**batch).pooler_output


@pytest.mark.parametrize("library", LIBRARIES)
@pytest.mark.parametrize("tune_blocks", [0, 1, 2])
def test_frame_features_equal_the_librarys_own_image_embedding(clip_dirs, library, tune_blocks):
    critic = Critic(config(clip_dirs[library], tower_tune_blocks=tune_blocks)).eval()
    clip = local_clip(clip_dirs[library])
    x = frames(5)
    with torch.no_grad():
        ours = critic.tower.embedding(critic.encode_frozen(x))  # through the cached part and the tuned top copy
        theirs = library_image_embedding(library, clip, clip.pixels(x))
    assert ours.shape == (5, 16)
    torch.testing.assert_close(ours, theirs, rtol=0, atol=1e-5)
    frozen_shape = (5, 16) if tune_blocks == 0 else (5, 17, 32)  # the embedding, or the class + 16 patch tokens
    assert critic.encode_frozen(x).shape == frozen_shape
    assert len(critic.tower.tuned_parameters()) == (
        0 if tune_blocks == 0 else len(list(critic.tower.top_blocks.parameters())) + 3
    )


@pytest.mark.parametrize("library", LIBRARIES)
def test_caption_embeddings_equal_the_librarys_own_text_embedding(clip_dirs, library):
    critic = Critic(config(clip_dirs[library])).eval()
    clip = local_clip(clip_dirs[library])
    with torch.no_grad():
        torch.testing.assert_close(critic.tower.encode_text(CAPTIONS), library_text_embedding(library, clip, CAPTIONS),
                                   rtol=0, atol=1e-5)  # fmt: skip
        assert critic.encode_text(CAPTIONS).shape == (3, 32)


def test_frames_are_resized_close_to_the_librarys_pil_preprocessing(clip_dirs):
    """Ours resizes in torch (batch-free, on the device); open_clip's transform resizes a PIL image
    with Pillow's bicubic kernel. The gap, in the normalised pixels the tower sees, is bounded here."""
    import open_clip
    from PIL import Image

    clip = local_clip(clip_dirs["open_clip"])
    preprocess = open_clip.image_transform(clip.image_size, is_train=False, mean=clip.mean, std=clip.std)
    x = frames(4, size=96)
    ours = clip.pixels(x)  # (4, 3, 32, 32)
    theirs = torch.stack([preprocess(Image.fromarray(f.numpy())) for f in x])  # (4, 3, 32, 32)
    gap = (ours - theirs).abs()
    assert gap.mean() < 0.1 and gap.max() < 1.0, (gap.mean().item(), gap.max().item())  # of a range about 4 wide


@pytest.mark.parametrize("library", LIBRARIES)
def test_the_clip_critic_is_causal_and_streams_like_offline_scoring(clip_dirs, library):
    model = Critic(config(clip_dirs[library], tower_tune_blocks=1)).eval()
    videos, captions = model.fake_batch(2, frames=12, size=48)  # CLIP resizes to its own 32 px
    with torch.no_grad():
        scores = model(videos, captions)
        changed = videos.clone()
        changed[:, 6:] = 0
        torch.testing.assert_close(model(changed, captions)[:, :6], scores[:, :6])
        feats = model.encode_frames(videos[0])  # (12, W); frame by frame below
        one_by_one = torch.cat([model.encode_frames(videos[0, t : t + 1]) for t in range(12)])
        torch.testing.assert_close(feats, one_by_one, rtol=1e-4, atol=1e-5)
        streamed = model.score(model.encode_text(captions[:1]), feats[window(11, 12)][None])[0, -1]
        torch.testing.assert_close(streamed, scores[0, -1], rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("library", LIBRARIES)
def test_a_checkpoint_records_the_weights_and_loads_only_beside_them(clip_dirs, library, tmp_path, kit):
    model = Critic(config(clip_dirs[library], tower_tune_blocks=1)).eval()
    with torch.no_grad():
        model.tower.proj.bias += 0.5  # trained: differs from a fresh head
    checkpoint.save(tmp_path / "ckpt", model, extra={"render": kit.TINY_RENDER})
    recorded = json.loads((tmp_path / "ckpt" / "config.json").read_text())["tower"]
    assert recorded == {"name": "clip", "library": library, "sha256": weights_sha256(clip_dirs[library])}
    from safetensors import safe_open

    with safe_open(str(tmp_path / "ckpt" / "model.safetensors"), "pt") as weights:
        tower_keys = {k.split(".")[1] for k in weights.keys() if k.startswith("tower.")}
    assert tower_keys == {
        "proj",
        "top_blocks",
        "top_norm",
        "top_projection",
    }  # CLIP's own weights stay in their directory
    loaded, _ = checkpoint.load(tmp_path / "ckpt")
    videos, captions = model.fake_batch(1, size=32)
    with torch.no_grad():
        torch.testing.assert_close(loaded(videos, captions), model(videos, captions))

    moved = shutil.copytree(clip_dirs[library], tmp_path / "moved")  # the same weights elsewhere: fine
    relocated, _ = checkpoint.load(tmp_path / "ckpt", clip_path=moved)
    with torch.no_grad():
        torch.testing.assert_close(relocated(videos, captions), model(videos, captions))

    maker = kit.make_open_clip_dir if library == "open_clip" else kit.make_transformers_clip_dir
    other = maker(tmp_path / "other", seed=1)  # same architecture, other weights
    with pytest.raises(CheckpointError, match=f"trained on the tower clip sha256 {recorded['sha256'][:12]}"):
        checkpoint.load(tmp_path / "ckpt", clip_path=other)
    with pytest.raises(CheckpointError, match="no such CLIP directory"):
        checkpoint.load(tmp_path / "ckpt", clip_path=tmp_path / "nowhere")


def test_bad_directories_get_a_clear_error_naming_the_path(clip_dirs, tmp_path):
    with pytest.raises(ValueError, match="need --model.clip-path"):
        ModelConfig(image_encoder="clip")
    with pytest.raises(ValueError, match="text-encoder clip needs --model.image-encoder clip"):
        ModelConfig(image_encoder="efficientnet-lite0", text_encoder="clip", clip_path=str(tmp_path))
    with pytest.raises(ClipError, match=f"{tmp_path / 'missing'}: no such CLIP directory"):
        Critic(config(tmp_path / "missing"))
    with pytest.raises(ClipError, match=f"{tmp_path} is not a local CLIP directory"):
        Critic(config(tmp_path))
    bert = tmp_path / "bert"
    bert.mkdir()
    (bert / "config.json").write_text(json.dumps({"model_type": "bert"}))
    with pytest.raises(ClipError, match="is a 'bert' model, not a CLIP"):
        Critic(config(bert))
    no_weights = shutil.copytree(clip_dirs["open_clip"], tmp_path / "no-weights")
    (no_weights / "open_clip_model.safetensors").unlink()
    with pytest.raises(ClipError, match=f"{no_weights} has no weights file"):  # never a silently random tower
        Critic(config(no_weights))
    with pytest.raises(ClipError, match="tower-tune-blocks 3, but its image tower has 2 blocks"):
        Critic(config(clip_dirs["transformers"], tower_tune_blocks=3))


@pytest.mark.parametrize("library", LIBRARIES)
def test_the_server_traces_the_frozen_clip_part_to_the_same_features(clip_dirs, library):
    from vlc_service.model.graph import tower_graph

    for tune_blocks in (0, 1):
        critic = Critic(config(clip_dirs[library], tower_tune_blocks=tune_blocks)).eval()
        traced = tower_graph(critic, "trace", 32)
        for n in (1, 3):
            x = frames(n, size=32, seed=n)
            with torch.inference_mode():
                torch.testing.assert_close(traced(x), critic.encode_frozen(x), rtol=0, atol=1e-5)


def test_caption_embeddings_are_cached_on_the_cpu_and_bounded(clip_dirs):
    from vlc_service.model.caption_cache import CaptionCache

    clip = local_clip(clip_dirs["transformers"])
    clip._text_cache = CaptionCache(capacity=2)
    first = clip.encode_text(CAPTIONS[:2])
    assert first.device.type == "cpu" and len(clip._text_cache) == 2
    again = clip.encode_text(CAPTIONS[2:])  # a third caption: the least recent goes, never more than 2 kept
    assert len(clip._text_cache) == 2 and again.shape == (1, 16) and CAPTIONS[0] not in clip._text_cache
    torch.testing.assert_close(clip.encode_text(CAPTIONS[1:2]), first[1:2], rtol=0, atol=0)  # kept, not recomputed


def test_a_weights_file_the_libraries_do_not_read_is_no_weights(clip_dirs, tmp_path):
    odd = shutil.copytree(clip_dirs["open_clip"], tmp_path / "odd")
    (odd / "open_clip_model.safetensors").rename(odd / "open_clip_model.pt")  # open_clip would build a random tower
    with pytest.raises(ClipError, match="has no weights file"):
        Critic(config(odd))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("library", LIBRARIES)
def test_on_a_gpu_frames_and_captions_meet_the_shared_model_where_it_is(clip_dirs, library):
    critic = Critic(config(clip_dirs[library], tower_tune_blocks=1)).to("cuda").eval()
    videos, captions = critic.fake_batch(2, frames=4, size=32)
    with torch.no_grad():
        scores = critic(videos.cuda(), captions)  # the tower moves the shared CLIP to the GPU first
        assert scores.device.type == "cuda" and critic.encode_text(captions).device.type == "cuda"
