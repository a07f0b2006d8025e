"""The critic on tiny random models: shapes, causality, and streaming == offline."""

import pytest
import torch

from vlc_service.model import Critic, ModelConfig, window


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return Critic(ModelConfig.tiny()).eval()


def test_shapes(model):
    videos, captions = model.fake_batch(3)
    W = model.config.width
    feats = model.encode_frames(videos.flatten(0, 1))
    assert feats.shape == (3 * 12, W)
    text = model.encode_text(captions)
    assert text.shape == (3, W)
    assert model.score(text, feats.view(3, 12, W)).shape == (3, 12)
    assert model(videos, captions).shape == (3, 12)
    assert model.pairwise_scores(text, feats.view(3, 12, W)[:2]).shape == (3, 2, 12)


def test_pairwise_scores_equal_scoring_each_pair(model):
    videos, captions = model.fake_batch(3)
    with torch.no_grad():
        feats = model.encode_frames(videos.flatten(0, 1)).view(3, 12, -1)
        text = model.encode_text(captions)
        pairs = model.pairwise_scores(text, feats)
        for c in range(3):
            for v in range(3):
                torch.testing.assert_close(pairs[c, v], model.score(text[c : c + 1], feats[v : v + 1])[0])


def test_a_later_frame_never_changes_an_earlier_prefix_score(model):
    videos, captions = model.fake_batch(1)
    changed = videos.clone()
    changed[0, 7:] = 255 - changed[0, 7:]
    with torch.no_grad():
        before, after = model(videos, captions), model(changed, captions)
    torch.testing.assert_close(before[0, :7], after[0, :7])
    assert not torch.allclose(before[0, 7:], after[0, 7:])


def test_scores_depend_on_the_caption(model):
    videos, _ = model.fake_batch(1)
    with torch.no_grad():
        a, b = model(videos, ["Open a drawer"]), model(videos, ["Close a drawer"])
    assert not torch.allclose(a, b)


def test_frame_features_do_not_depend_on_the_batch(model):
    videos, _ = model.fake_batch(2)
    frames = videos.flatten(0, 1)
    with torch.no_grad():
        torch.testing.assert_close(model.encode_frames(frames)[:1], model.encode_frames(frames[:1]))


def test_streaming_with_cached_features_equals_offline_windows(model):
    # What the server does (one encoder pass per new frame, a window over the cache) must give
    # what scoring the same 12 frames offline gives.
    T = 30
    video, captions = model.fake_batch(1, frames=T, seed=1)
    with torch.no_grad():
        text = model.encode_text(captions[:1])
        cache = []
        for t in range(T):
            cache.append(model.encode_frames(video[0, t : t + 1])[0])
            idx = window(t, 12)
            streamed = model.score(text, torch.stack([cache[i] for i in idx])[None])[0, -1]
            offline = model(video[:, idx], captions[:1])[0, -1]
            torch.testing.assert_close(streamed, offline, rtol=1e-5, atol=1e-5)


def test_window():
    assert window(0, 12) == [0] * 12
    assert window(11, 12) == list(range(12))
    assert window(110, 12)[0] == 0 and window(110, 12)[-1] == 110 and len(window(110, 12)) == 12
    assert window(5, 12) == sorted(window(5, 12)) and set(window(5, 12)) == set(range(6))


def test_bad_inputs(model):
    with pytest.raises(ValueError, match="uint8 frames"):
        model.encode_frames(torch.zeros(2, 3, 32, 32))
    with pytest.raises(ValueError, match="positions for 12"):
        model.score(torch.zeros(1, 32), torch.zeros(1, 13, 32))
    with pytest.raises(ValueError, match="unknown text encoder"):
        ModelConfig(text_encoder="bert")
    with pytest.raises(ValueError, match=r"MiniLM's own width \(384\)"):
        ModelConfig(text_dim=16)  # the default text encoder is minilm


def test_a_config_with_retired_fields_at_the_shipped_values_loads_and_other_values_are_refused():
    data = ModelConfig.tiny().to_dict()
    assert ModelConfig.from_dict({**data, "input_norm": False, "tower_grid": 1}) == ModelConfig.tiny()
    for retired in ({"input_norm": True}, {"tower_grid": 3}):
        with pytest.raises(ValueError, match=f"{next(iter(retired))}=.* was retired after commit b0255f2"):
            ModelConfig.from_dict({**data, **retired})


def test_a_tuned_caption_moves_only_its_own_token_and_an_untouched_offset_changes_nothing(model, tmp_path):
    import dataclasses

    from vlc_service import checkpoint

    videos, captions = model.fake_batch(3)
    tuned = Critic(dataclasses.replace(model.config, tuned_captions=(captions[0], captions[2]))).eval()
    tuned.load_state_dict({**model.state_dict(), "caption_offsets": tuned.caption_offsets.detach()})
    with torch.no_grad():
        torch.testing.assert_close(tuned(videos, captions), model(videos, captions), rtol=0, atol=0)  # zero offsets
        tuned.caption_offsets[0] = 1.0
        before, after = model.encode_text(captions), tuned.encode_text(captions)
    assert not torch.equal(after[0], before[0])
    assert torch.equal(after[1], before[1]) and torch.equal(after[2], before[2])  # untuned, and tuned at zero
    checkpoint.save(tmp_path / "ckpt", tuned, extra={"captions": captions, "render": {"width": 32, "height": 32}})
    loaded, config = checkpoint.load(tmp_path / "ckpt")
    assert config.model.tuned_captions == (captions[0], captions[2])
    with torch.no_grad():
        torch.testing.assert_close(loaded.encode_text(captions), after, rtol=0, atol=0)
    with pytest.raises(ValueError, match="twice"):
        dataclasses.replace(model.config, tuned_captions=("a", "a"))


def test_the_deep_adapter_at_zero_scores_as_without_and_each_row_moves_only_its_own_caption(model, tmp_path):
    """Deep caption tuning: a caption's code carries its token and its own layer and head offsets;
    at zero the critic scores bit for bit as the untuned one (the manual layer loop is the
    encoder's), a moved row changes its caption's scores alone, and the checkpoint keeps it."""
    import dataclasses

    from vlc_service import checkpoint

    videos, captions = model.fake_batch(3)
    deep = Critic(dataclasses.replace(model.config, tuned_captions=(captions[0], captions[2]), caption_adapter="deep"))
    deep.load_state_dict({**model.state_dict(), **deep.caption_parameters()})
    deep.eval()
    assert set(deep.caption_parameters()) == {"caption_offsets", "caption_layer_offsets", "caption_head_offsets"}
    W, L = model.config.width, model.config.layers
    assert deep.code_width == W * (L + 1) and deep.encode_text(captions).shape == (3, W * (L + 1))
    with torch.no_grad():
        torch.testing.assert_close(deep(videos, captions), model(videos, captions), rtol=0, atol=0)
        for name in ("caption_layer_offsets", "caption_head_offsets"):  # each part alone moves its caption
            moved = deep.caption_parameters()[name]
            moved[deep.caption_rows[captions[0]]] = 0.5
            scores, before = deep(videos, captions), model(videos, captions)
            assert not torch.equal(scores[0], before[0]), name
            assert torch.equal(scores[1], before[1]) and torch.equal(scores[2], before[2])  # untuned, tuned at zero
            moved.zero_()
    with torch.no_grad():
        deep.caption_head_offsets[deep.caption_rows[captions[0]]] = 0.5
    checkpoint.save(tmp_path / "deep", deep, extra={"captions": captions, "render": {"width": 32, "height": 32}})
    loaded, config = checkpoint.load(tmp_path / "deep")
    assert config.model.caption_adapter == "deep"
    with torch.no_grad():
        torch.testing.assert_close(loaded(videos, captions), deep(videos, captions), rtol=0, atol=0)
    assert "caption_adapter" not in model.config.to_dict()  # a token critic's config.json reads as before
    with pytest.raises(ValueError, match="caption adapter"):
        dataclasses.replace(model.config, caption_adapter="wide")
