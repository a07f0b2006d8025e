"""One bounded caption cache for the caption tokens, MiniLM's and CLIP's text embeddings."""

import pytest
import torch

from vlc_service.model.caption_cache import CaptionCache


class Encoder:
    def __init__(self) -> None:
        self.calls: list[list[str]] = []

    def __call__(self, captions: list[str]) -> torch.Tensor:
        self.calls.append(captions)
        return torch.tensor([[float(len(c)), float(ord(c[0]))] for c in captions])  # (N, 2)


def test_each_caption_is_encoded_once_and_the_least_recently_used_go_beyond_capacity():
    cache, encode = CaptionCache(capacity=2), Encoder()
    out = cache.get(["bb", "a", "bb"], encode)
    assert out.shape == (3, 2) and out[0].tolist() == [2.0, 98.0] and torch.equal(out[0], out[2])
    assert encode.calls == [["a", "bb"]]  # one call, each new caption once
    cache.get(["a"], encode)  # "a" is now the most recent
    cache.get(["ccc"], encode)  # over capacity: "bb", the least recently used, goes
    assert "a" in cache and "ccc" in cache and "bb" not in cache and len(cache) == 2
    cache.get(["bb"], encode)
    assert encode.calls[-1] == ["bb"]  # encoded again once dropped


def test_pinned_captions_are_never_dropped_nor_encoded():
    cache, encode = CaptionCache(capacity=1), Encoder()
    table = {"open the drawer": torch.tensor([9.0, 9.0])}
    cache.pin(table)
    for caption in ("x", "y", "z"):
        cache.get([caption], encode)
    out = cache.get(["open the drawer", "z"], encode)
    assert out[0].tolist() == [9.0, 9.0] and all("open the drawer" not in call for call in encode.calls)
    assert len(cache) == 2  # the pinned one and the most recent
    with pytest.raises(ValueError, match=">= 1"):
        CaptionCache(capacity=0)
