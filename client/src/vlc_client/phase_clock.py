"""Wall seconds per named part of a loop, for the profiles actors write (torch-free, numpy-free)."""

from __future__ import annotations

import collections
import contextlib
import time


class PhaseClock:
    """`with clock("update"): ...` adds the block's wall seconds to `clock.seconds["update"]`."""

    def __init__(self) -> None:
        self.seconds: collections.Counter[str] = collections.Counter()

    @contextlib.contextmanager
    def __call__(self, name: str):
        started = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[name] += time.perf_counter() - started
