"""The server's counters and latency percentiles, as the status queryable reports them."""

from __future__ import annotations

import collections
import threading
import time

import numpy as np


class ServerStats:
    """Thread-safe counters; latency percentiles over the most recent `window` observations."""

    def __init__(self, window: int = 4096) -> None:
        self._lock = threading.Lock()
        self._latency_us: collections.deque[int] = collections.deque(maxlen=window)
        self._batches: collections.deque[int] = collections.deque(maxlen=window)
        self.started = time.monotonic()
        self.observations = 0
        self.rewards = 0
        self.errors = 0
        self.overloaded = 0
        self.swaps = 0
        self.dropped = 0

    def received(self, n: int = 1) -> None:
        with self._lock:
            self.observations += n

    def answered(self, latency_us: int, ok: bool) -> None:
        with self._lock:
            if ok:
                self.rewards += 1
                self._latency_us.append(latency_us)
            else:
                self.errors += 1

    def batch(self, size: int) -> None:
        with self._lock:
            self._batches.append(size)

    def latency_ms(self, q: float) -> float:
        with self._lock:
            data = list(self._latency_us)
        return float(np.percentile(data, q)) / 1000 if data else 0.0

    def mean_batch(self) -> float:
        with self._lock:
            return float(np.mean(self._batches)) if self._batches else 0.0

    @property
    def uptime_s(self) -> float:
        return time.monotonic() - self.started
