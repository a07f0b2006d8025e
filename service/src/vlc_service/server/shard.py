"""Which actors a server replica answers: a fixed share of the actor-id key space.

With several `vlc-server` replicas behind one router, every replica receives every
Observation (they all subscribe to vlc/<ns>/obs/*), and each answers only the actors it owns:

    replica I of N owns actor A  <=>  crc32(A) mod N == I

The rule needs nothing from the actors and no coordination between replicas: every actor
has exactly one owner as long as the replicas are started with 0/N .. N-1/N. An actor whose
replica is down gets no answers (its RewardClient times out); start a replacement with the
same --shard to take its share over.
"""

from __future__ import annotations

import dataclasses
import zlib


@dataclasses.dataclass(frozen=True)
class Shard:
    index: int = 0
    count: int = 1

    def __post_init__(self) -> None:
        if self.count < 1 or not 0 <= self.index < self.count:
            raise ValueError(f"a shard is I/N with 0 <= I < N, got {self.index}/{self.count}")

    @classmethod
    def parse(cls, text: str) -> Shard:
        index, slash, count = text.partition("/")
        if not slash or not index.isdigit() or not count.isdigit():
            raise ValueError(f"--shard must look like I/N (e.g. 0/2), got {text!r}")
        return cls(int(index), int(count))

    def owns(self, actor_id: str) -> bool:
        return self.count == 1 or zlib.crc32(actor_id.encode()) % self.count == self.index

    def __str__(self) -> str:
        return f"{self.index}/{self.count}"
