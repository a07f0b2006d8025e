"""A subscription whose samples wait in a bounded queue until the owner's thread takes them.

Zenoh's callback runs on Zenoh's thread and must never block (docs/design.md), so it only
copies the payload and queues it; when the queue is full the sample is dropped and counted.
The closed loop's trainer (episodes), the actors (relabels) and vlc-record (observations) read
theirs this way: `payloads` drains what is queued, `get` waits for the next one.
"""

from __future__ import annotations

import queue
from collections.abc import Iterator

import zenoh


class BoundedInbox:
    def __init__(self, session: zenoh.Session, key: str, max_queued: int) -> None:
        self._queue: queue.Queue[bytes] = queue.Queue(maxsize=max_queued)
        self.dropped = 0
        self._sub = session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:  # Zenoh's thread: copy and queue, nothing else
        try:
            self._queue.put_nowait(sample.payload.to_bytes())
        except queue.Full:
            self.dropped += 1

    def get(self, timeout: float) -> bytes | None:
        """The oldest queued payload, waiting up to `timeout` seconds for one (None: none came)."""
        try:
            return self._queue.get(timeout=timeout)
        except queue.Empty:
            return None

    def empty(self) -> bool:
        return self._queue.empty()

    def payloads(self) -> Iterator[bytes]:
        """Every payload queued so far, oldest first."""
        while True:
            try:
                yield self._queue.get_nowait()
            except queue.Empty:
                return

    def close(self) -> None:
        self._sub.undeclare()
