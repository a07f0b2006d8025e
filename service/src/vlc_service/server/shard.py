"""Which actors a server replica answers, when several share them behind one router.

Every replica receives every Observation (they all subscribe to vlc/<ns>/obs/*); each answers
only what it owns. Two rules:

- `--shard I/N`, a fixed share: replica I of N owns actor A iff crc32(A) mod N == I. Nothing
  is coordinated, and an actor whose replica is down gets no answers until a replacement with
  the same --shard starts.
- `--shard auto`, shares by the live replicas (their liveliness tokens): a new episode goes to
  the replica with the highest rendezvous weight hash(actor, replica) among those alive, so a
  replica's death moves only its own actors, evenly, and a joiner takes its share of new
  episodes. A running episode stays where it is: each observation names the replica that
  answered the episode so far (Observation.server_id, echoed by the client from Reward), and
  only that replica answers it while it lives. When it is gone, the actor's rendezvous owner
  answers the next step with UNKNOWN_EPISODE (it never saw the episode), and the client
  starts a new episode, which the owner then serves.

A client may see a replica's token go before a survivor does, and start its new episode in
between: the survivor, still counting the dead replica, passes over that step 0. So each
replica keeps, for a second, the first steps it passed over (observations that name no
replica), and when a replica leaves it takes back those it now owns (`on_left`; app.py). A step
0 the dying replica answered in its last second may so be answered twice; the client keeps the
first answer of each step.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import threading
import zlib
from collections.abc import Callable

import zenoh

log = logging.getLogger("vlc.server")


@dataclasses.dataclass(frozen=True)
class Shard:
    index: int = 0
    count: int = 1

    def __post_init__(self) -> None:
        if self.count < 1 or not 0 <= self.index < self.count:
            raise ValueError(f"a shard is I/N with 0 <= I < N, got {self.index}/{self.count}")

    @classmethod
    def parse(cls, text: str) -> Shard | LiveShare:
        if text == "auto":
            return LiveShare()
        index, slash, count = text.partition("/")
        if not slash or not index.isdigit() or not count.isdigit():
            raise ValueError(f"--shard must be auto or look like I/N (e.g. 0/2), got {text!r}")
        return cls(int(index), int(count))

    @property
    def shared(self) -> bool:
        return self.count > 1

    def owns(self, actor_id: str, served_by: str = "") -> bool:
        return self.count == 1 or zlib.crc32(actor_id.encode()) % self.count == self.index

    def __str__(self) -> str:
        return f"{self.index}/{self.count}"


def weight(actor_id: str, replica: str) -> bytes:
    """The rendezvous weight of a replica for an actor: the same on every machine and Python."""
    return hashlib.blake2b(f"{actor_id}\0{replica}".encode(), digest_size=8).digest()


def owner(actor_id: str, replicas: set[str] | frozenset[str]) -> str | None:
    """The replica that serves the actor's new episodes (None when none is alive)."""
    return max(replicas, key=lambda r: weight(actor_id, r), default=None)


class LiveShare:
    """`--shard auto`: ownership by rendezvous hashing over the replicas whose tokens are alive.

    `me` is set when the server starts; the live set follows the liveliness tokens (a Zenoh
    callback calls `joined` / `left`, which only update a set)."""

    def __init__(self) -> None:
        self.me = ""
        self._live: frozenset[str] = frozenset()
        self._lock = threading.Lock()
        self.on_left: Callable[[str], None] | None = None
        """Called (on Zenoh's thread: it must not block) after a replica has left the live set."""

    shared = True

    def joined(self, replica: str) -> None:
        with self._lock:
            self._live = self._live | {replica}

    def left(self, replica: str) -> None:
        with self._lock:
            self._live = self._live - {replica}

    @property
    def live(self) -> frozenset[str]:
        return self._live | {self.me}  # always counts itself, even before its own token echoes back

    def owns(self, actor_id: str, served_by: str = "") -> bool:
        """Answer this observation? Its episode's replica while that one lives, else the actor's owner."""
        live = self.live
        if served_by and served_by in live:
            return served_by == self.me
        return owner(actor_id, live) == self.me

    def follow(self, session: zenoh.Session, alive_key: str) -> zenoh.LivelinessSubscriber:
        """Follow the replicas' tokens on `alive_key`: those alive now (asked and waited for),
        then each that joins or leaves. Returns the subscriber (undeclare it to stop)."""
        subscriber = session.liveliness().declare_subscriber(alive_key, self._on_token, history=True)
        for reply in session.liveliness().get(alive_key, timeout=2.0):
            if reply.ok is not None:
                self.joined(_replica_of(str(reply.ok.key_expr)))
        return subscriber

    def _on_token(self, sample: zenoh.Sample) -> None:  # a Zenoh callback: only updates the set
        replica = _replica_of(str(sample.key_expr))
        if sample.kind == zenoh.SampleKind.PUT:
            self.joined(replica)
        else:
            self.left(replica)
            log.info("replica %s left; its actors move to the others (%s)", replica, self)
            if self.on_left is not None:
                self.on_left(replica)

    def __str__(self) -> str:
        return f"auto ({len(self.live)} live)"


def _replica_of(key: str) -> str:
    return key.rsplit("/", 1)[-1]  # vlc/<ns>/alive/server/<id>
