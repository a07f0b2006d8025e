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
replica), and when a replica leaves it hands those it now owns back to its server to answer. A
step 0 the dying replica answered in its last second may so be answered twice; the client keeps
the first answer of each step.

Both are a `ShardPolicy`, which the server is handed (cli.py parses --shard): the server asks it
whether it owns an observation, gives it what it passes over, and starts it with its id and a
way to take observations back; it knows nothing of either rule.
"""

from __future__ import annotations

import collections
import dataclasses
import hashlib
import logging
import threading
import time
import zlib
from collections.abc import Callable
from typing import NamedTuple, Protocol

import zenoh

from vlc_client import keys

log = logging.getLogger("vlc.server")

# How long, and how many bytes of, first steps passed over to another replica are kept, to be
# taken back if that replica dies meanwhile.
PASSED_OVER_S = 1.0
PASSED_OVER_BYTES = 32 << 20


class PassedOver(NamedTuple):
    """A first step kept by `LiveShare` in case its replica is dying."""

    actor_id: str
    payload: bytes
    t_ns: int  # time.perf_counter_ns() at arrival


TakeBack = Callable[[list[PassedOver]], None]
"""The server's way to queue observations a policy hands back (called on Zenoh's thread: must not block)."""


class ShardPolicy(Protocol):
    """Which observations a replica answers (`Shard` or `LiveShare`)."""

    @property
    def shared(self) -> bool:
        """Other replicas share the actors (False: answer everything, ask nothing)."""

    def start(self, session: zenoh.Session, namespace: str, me: str, take_back: TakeBack) -> list:
        """Begin as replica `me`; returns the Zenoh entities to undeclare at close."""

    def owns(self, actor_id: str, served_by: str = "") -> bool:
        """Answer this observation (of an episode answered so far by `served_by`, or a new one)?"""

    def passed_over(self, actor_id: str, payload: bytes, t_ns: int, served_by: str) -> None:
        """An observation this replica does not own (a policy may hand it back later)."""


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

    def start(self, session: zenoh.Session, namespace: str, me: str, take_back: TakeBack) -> list:
        return []  # nothing to follow: the rule is fixed

    def passed_over(self, actor_id: str, payload: bytes, t_ns: int, served_by: str) -> None:
        pass  # its owner is fixed too: a replacement with the same --shard answers it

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

    `me` is set when the server starts it; the live set follows the liveliness tokens (a Zenoh
    callback calls `joined` / `left`, which only update a set, and hands back the first steps
    passed over that are this replica's now)."""

    def __init__(self) -> None:
        self.me = ""
        self._live: frozenset[str] = frozenset()
        self._lock = threading.Lock()
        self._take_back: TakeBack | None = None
        self._passed: collections.deque[PassedOver] = collections.deque()  # first steps passed over, oldest first
        self._passed_bytes = 0
        self._passed_lock = threading.Lock()

    shared = True

    def start(self, session: zenoh.Session, namespace: str, me: str, take_back: TakeBack) -> list:
        # Before the first observation: a live replica must never be taken for a dead one.
        self.me, self._take_back = me, take_back
        return [self.follow(session, keys.alive_servers(namespace))]

    def passed_over(self, actor_id: str, payload: bytes, t_ns: int, served_by: str) -> None:
        """Keep a first step (it names no replica) for PASSED_OVER_S, in case its replica is dying."""
        if served_by:
            return
        with self._passed_lock:
            self._passed.append(PassedOver(actor_id, payload, t_ns))
            self._passed_bytes += len(payload)
            cutoff = t_ns - int(PASSED_OVER_S * 1e9)
            while self._passed and (self._passed[0].t_ns < cutoff or self._passed_bytes > PASSED_OVER_BYTES):
                self._passed_bytes -= len(self._passed.popleft().payload)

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
            self._hand_back(replica)

    def _hand_back(self, replica: str) -> None:
        """`replica` left: the recent first steps passed over that are ours now go to the server."""
        cutoff = time.perf_counter_ns() - int(PASSED_OVER_S * 1e9)
        with self._passed_lock:
            passed, self._passed, self._passed_bytes = list(self._passed), collections.deque(), 0
        taken = [a for a in passed if a.t_ns >= cutoff and self.owns(a.actor_id)]
        if taken and self._take_back is not None:
            self._take_back(taken)
            log.info("took back %d first steps passed over to %s, which left", len(taken), replica)

    def __str__(self) -> str:
        return f"auto ({len(self.live)} live)"


def _replica_of(key: str) -> str:
    return key.rsplit("/", 1)[-1]  # vlc/<ns>/alive/server/<id>
