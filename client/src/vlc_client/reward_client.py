"""RewardClient: send what the camera sees, get the critic's reward for it.

    with RewardClient(session, actor_id="arm-0") as critic:       # fails fast if no vlc-server
        r = critic.reward("ep-0", step=0, frame=frame, caption="open the drawer")   # blocking
        future = critic.submit("ep-0", 1, frame, caption)                          # or not
        ...
        r = future.result(timeout=5)

Each observation is matched to its own answer by (episode, step); a Reward resolves its
future with a `RewardResult`, an Error with a `CriticError` carrying the server's code and
message. Nothing hangs: `reward` times out (`RewardTimeout`), and when the last server's
liveliness token goes away every waiting future fails with `NoServerError` at once.

Threads: Zenoh's callbacks only queue raw samples; one dispatcher thread parses them and
resolves futures, so callbacks added to a future never run on Zenoh's thread.
"""

from __future__ import annotations

import collections
import concurrent.futures
import dataclasses
import queue
import threading
import time

import numpy as np
import zenoh

from vlc_client import codec, keys
from vlc_client.proto import Error, ErrorCode, Observation, Reward, Status
from vlc_client.server_process import query_status


class NoServerError(RuntimeError):
    """No vlc-server is reachable on this namespace (none came up, or the last one went away)."""


class PayloadTooLarge(ValueError):
    """The observation is larger than the server accepts (its Status.max_payload_bytes); nothing was sent."""


class RewardTimeout(TimeoutError):
    """The server did not answer in time."""


# What a lost critic looks like from a blocking call: its last server's token went (or the
# replica that served the episode), or nobody answered within the timeout (a killed server's
# token outlives it by Zenoh's lease).
LOST = (NoServerError, RewardTimeout)


class CriticError(RuntimeError):
    """The server answered an observation with an Error."""

    def __init__(self, error: Error) -> None:
        self.code = error.code
        self.code_name = ErrorCode.Name(error.code)
        self.episode_id, self.step = error.episode_id, error.step
        super().__init__(f"{self.code_name} for {error.episode_id!r} step {error.step}: {error.message}")


@dataclasses.dataclass(frozen=True)
class RewardResult:
    episode_id: str
    step: int
    reward: float
    """score_t - score_0."""
    score: float
    model_version: str
    server_us: int
    latency_s: float
    """From publishing the observation to receiving its answer."""
    server_id: str = ""
    """The replica that answered."""


class RewardClient:
    def __init__(
        self,
        session: zenoh.Session,
        actor_id: str,
        namespace: str = keys.DEFAULT_NAMESPACE,
        *,
        timeout: float = 10.0,
        wait_for_server: float = 5.0,
        max_pending: int = 10_000,
    ) -> None:
        self.session = session
        self.actor_id = keys.check_name(actor_id, "actor id")
        self.namespace = keys.check_name(namespace, "namespace")
        self.timeout = timeout
        self.max_pending = max_pending
        self._pending: dict[tuple[str, int], tuple[concurrent.futures.Future, float]] = {}
        self._lock = threading.Lock()
        self._samples: queue.Queue = queue.Queue()
        self._servers: set[str] = set()
        self._closed = threading.Event()
        self._max_payload: int | None = None  # the server's limit, read from its status at the first submit
        # episode -> the replica that answered it (echoed in its next observations, see server/shard.py)
        self._served_by: collections.OrderedDict[str, str] = collections.OrderedDict()
        # One subscription for Rewards and Errors: Zenoh orders samples within a subscription only.
        self._answers = session.declare_subscriber(
            keys.answers(namespace, actor_id), self._on_answer, allowed_origin=zenoh.Locality.REMOTE
        )
        self._alive = session.liveliness().declare_subscriber(
            keys.alive_servers(namespace), lambda s: self._samples.put(("alive", s.kind, str(s.key_expr))), history=True
        )
        # BLOCK: Zenoh's default (DROP) may silently drop frames of a burst.
        self._obs = session.declare_publisher(
            keys.obs(namespace, actor_id), congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._dispatcher = threading.Thread(target=self._dispatch, name=f"vlc-client-{actor_id}", daemon=True)
        self._dispatcher.start()
        self.wait_for_server(wait_for_server)
        self._wait_for_route(wait_for_server)

    # -- servers ----------------------------------------------------------------------------

    def servers(self) -> list[str]:
        """The ids of the servers whose liveliness tokens are visible now."""
        with self._lock:
            return sorted(self._servers)

    def wait_for_server(self, timeout: float) -> list[str]:
        deadline = time.monotonic() + timeout
        while not self.servers():
            if time.monotonic() >= deadline:
                self.close()
                raise NoServerError(
                    f"no vlc-server on namespace {self.namespace!r}: no liveliness token on "
                    f"{keys.alive_servers(self.namespace)} within {timeout:g} s; start one (`vlc-server`) "
                    "or check the endpoints this session connects to"
                )
            time.sleep(0.02)
        return self.servers()

    def _wait_for_route(self, timeout: float) -> None:
        """Until Zenoh knows a subscriber of this actor's observations, so the first one is not lost.

        A server declares its subscriber before its liveliness token, but a session that has
        just opened may see the token before the subscriber's route; a put published then
        reaches no one. Zenoh's matching status says when the route exists.
        """
        deadline = time.monotonic() + timeout
        while not self._obs.matching_status.matching:
            if time.monotonic() >= deadline:
                self.close()
                raise NoServerError(
                    f"a vlc-server's token is on {keys.alive_servers(self.namespace)}, but no subscriber of "
                    f"{keys.obs(self.namespace, self.actor_id)} appeared within {timeout:g} s"
                )
            time.sleep(0.005)

    def status(self, timeout: float = 5.0) -> Status:
        """The Status of one server (model version, render spec, counts); NoServerError if none answers."""
        status = query_status(self.session, self.namespace, timeout)
        if status is None:
            raise NoServerError(f"no vlc-server answered on {keys.status(self.namespace)} within {timeout:g} s")
        return status

    # -- observations -----------------------------------------------------------------------

    def submit(
        self,
        episode_id: str,
        step: int,
        frame: np.ndarray,
        caption: str,
        *,
        last: bool = False,
        success: bool | None = None,
    ) -> concurrent.futures.Future:
        """Publish one observation; the future resolves to a RewardResult or fails with CriticError."""
        if self._closed.is_set():
            raise RuntimeError("the RewardClient is closed")
        if not self.servers():
            raise NoServerError(f"no vlc-server on namespace {self.namespace!r} (its liveliness token is gone)")
        with self._lock:
            served_by = self._served_by.get(episode_id, "") if step else ""
        obs = observation(self.actor_id, episode_id, step, frame, caption, last, success)
        obs.server_id = served_by
        payload = obs.SerializeToString()
        limit = self.max_payload_bytes()
        if limit and len(payload) > limit:
            raise PayloadTooLarge(
                f"step {step} of episode {episode_id!r} is {len(payload)} bytes; the server accepts at most {limit} "
                "(its --max-payload-bytes): send smaller frames or a shorter caption"
            )
        future: concurrent.futures.Future = concurrent.futures.Future()
        with self._lock:
            if len(self._pending) >= self.max_pending:
                raise RuntimeError(f"{len(self._pending)} observations await answers (max_pending); wait for some")
            if (episode_id, step) in self._pending:
                raise ValueError(f"step {step} of episode {episode_id!r} is already awaiting its answer")
            self._pending[(episode_id, step)] = (future, time.perf_counter())
        self._obs.put(payload)
        return future

    def max_payload_bytes(self) -> int:
        """The largest observation the server accepts (from its status, asked once; 0: unknown, not checked)."""
        if self._max_payload is None:
            status = query_status(self.session, self.namespace, timeout=5.0)
            self._max_payload = status.max_payload_bytes if status is not None else 0
        return self._max_payload

    def reward(self, episode_id: str, step: int, frame: np.ndarray, caption: str, **kwargs) -> RewardResult:
        """Blocking: the RewardResult of this observation (CriticError, RewardTimeout, NoServerError)."""
        future = self.submit(episode_id, step, frame, caption, **kwargs)
        try:
            return future.result(timeout=self.timeout)
        except concurrent.futures.TimeoutError:
            self.forget(episode_id, step)
            raise RewardTimeout(
                f"no answer for {episode_id!r} step {step} within {self.timeout:g} s "
                f"(servers seen: {self.servers() or 'none'})"
            ) from None

    def forget(self, episode_id: str, step: int) -> None:
        """Stop waiting for an answer (its future is cancelled)."""
        with self._lock:
            entry = self._pending.pop((episode_id, step), None)
        if entry is not None:
            entry[0].cancel()

    @property
    def pending(self) -> int:
        with self._lock:
            return len(self._pending)

    # -- Zenoh callbacks (queue only) and the dispatcher ------------------------------------

    def _on_answer(self, sample: zenoh.Sample) -> None:
        self._samples.put(("answer", str(sample.key_expr), sample.payload.to_bytes()))

    def _dispatch(self) -> None:
        while not self._closed.is_set():
            try:
                item = self._samples.get(timeout=0.1)
            except queue.Empty:
                continue
            if item[0] == "alive":
                self._on_liveliness(item[1], item[2])
            else:
                self._resolve(item[1], item[2])

    def _on_liveliness(self, kind: zenoh.SampleKind, key: str) -> None:
        server = key.rsplit("/", 1)[-1]
        with self._lock:
            if kind == zenoh.SampleKind.PUT:
                self._servers.add(server)
                return
            self._servers.discard(server)
            if self._servers:  # a replica went: only the episodes it served end (the others move theirs)
                moved = {e for e, s in self._served_by.items() if s == server}
                # An episode not answered yet (its step 0 in flight) may have gone to that replica
                # too: the survivors took it for the dead one's, so no answer would ever come.
                gone = [k for k in self._pending if k[0] in moved or k[0] not in self._served_by]
                waiting = [self._pending.pop(k) for k in gone]
                for episode in moved:
                    del self._served_by[episode]
                why = f"vlc-server {server}, which served this episode, went away; start a new episode"
            else:
                waiting, self._pending = list(self._pending.values()), {}
                why = f"vlc-server {server} went away with no other server left"
        for future, _ in waiting:
            future.set_exception(NoServerError(why))

    def _resolve(self, key: str, payload: bytes) -> None:
        kind = keys.kind_of(key)
        if kind not in ("reward", "error"):
            return
        message = Reward() if kind == "reward" else Error()
        try:
            message.ParseFromString(payload)
        except Exception:
            return  # not from a server of ours
        with self._lock:
            entry = self._pending.pop((message.episode_id, message.step), None)
            if kind == "reward" and message.server_id:
                self._served_by[message.episode_id] = message.server_id
                self._served_by.move_to_end(message.episode_id)
                while len(self._served_by) > 4096:
                    self._served_by.popitem(last=False)
            elif kind == "error" and message.code == ErrorCode.ERROR_CODE_UNKNOWN_EPISODE:
                self._served_by.pop(message.episode_id, None)
        if entry is None:
            return  # forgotten, timed out, or not ours (an Error for an unreadable payload)
        future, sent = entry
        if kind == "error":
            future.set_exception(CriticError(message))
            return
        future.set_result(
            RewardResult(
                message.episode_id,
                message.step,
                message.reward,
                message.score,
                message.model_version,
                message.server_us,
                time.perf_counter() - sent,
                message.server_id,
            )
        )

    def close(self) -> None:
        if self._closed.is_set():
            return
        self._closed.set()
        for entity in (self._answers, self._alive, self._obs):
            try:
                entity.undeclare()
            except Exception:  # the session may be closed already
                pass
        self._dispatcher.join(timeout=2) if threading.current_thread() is not self._dispatcher else None
        with self._lock:
            waiting, self._pending = list(self._pending.values()), {}
        for future, _ in waiting:
            future.cancel()

    def __enter__(self) -> RewardClient:
        return self

    def __exit__(self, *_exc) -> None:
        self.close()


def observation(
    actor_id: str,
    episode_id: str,
    step: int,
    frame: np.ndarray,
    caption: str,
    last: bool = False,
    success: bool | None = None,
) -> Observation:
    """The Observation of one step, stamped now; `success` is left unset when unknown."""
    obs = Observation(
        actor_id=actor_id,
        episode_id=episode_id,
        step=step,
        caption=caption,
        image=codec.encode_rgb8(frame),
        stamp_ns=time.time_ns(),
        last=last,
    )
    if success is not None:
        obs.success = success
    return obs
