"""Captions -> what an encoder made of them, each caption encoded once: one bounded cache for all.

    cache = CaptionCache(capacity=1024)
    tokens = cache.get(["open the drawer", ...], encode)   # (B, ...): encode() sees only the new ones

A server meets captions without end (every actor may send its own), so the cache keeps the
`capacity` most recently used and drops the rest; what `pin` was given (a checkpoint's caption
table, whose stored embeddings reproduce its recorded scores exactly) is never dropped. A lock
makes one cache safe to share between threads (the server's score queryable and its batch worker).
"""

from __future__ import annotations

import collections
import threading
from collections.abc import Callable, Mapping

import torch

Encode = Callable[[list[str]], torch.Tensor]  # N captions -> (N, ...)
FROZEN_TEXT_CAPACITY = 4096  # captions a frozen text encoder (MiniLM, CLIP's) keeps beside what it pinned


class CaptionCache:
    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"a caption cache holds >= 1 caption, got {capacity}")
        self.capacity = capacity
        self._recent: collections.OrderedDict[str, torch.Tensor] = collections.OrderedDict()
        self._pinned: dict[str, torch.Tensor] = {}
        self._lock = threading.Lock()

    def pin(self, encoded: Mapping[str, torch.Tensor]) -> None:
        """Keep these for good (computed earlier by the same encoder)."""
        with self._lock:
            for caption, value in encoded.items():
                self._pinned.setdefault(caption, value)
                self._recent.pop(caption, None)

    def get(self, captions: list[str], encode: Encode) -> torch.Tensor:
        """The captions' encodings stacked: (B, ...); one `encode` call for those not held."""
        with self._lock:
            new = sorted({c for c in captions if c not in self._pinned and c not in self._recent})
            if new:
                self._recent.update(zip(new, encode(new), strict=True))  # (N, ...)
            for c in captions:
                if c in self._recent:
                    self._recent.move_to_end(c)
            out = torch.stack([self._pinned.get(c, self._recent.get(c)) for c in captions])  # (B, ...)
            while len(self._recent) > self.capacity:
                self._recent.popitem(last=False)
            return out

    def __contains__(self, caption: str) -> bool:
        return caption in self._pinned or caption in self._recent

    def __len__(self) -> int:
        return len(self._pinned) + len(self._recent)
