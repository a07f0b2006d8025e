"""The critic on the bus: observations in, one Reward or Error out for each, in step order.

Threads, and why:
- Zenoh's callback thread only copies each sample into a bounded queue (never blocks, never
  calls Zenoh); when the queue is full the sample becomes a small "overloaded" record, so it
  is still answered, with an Error.
- The batch worker takes whatever has queued (up to --max-batch; while it holds fewer
  observations than there are live episodes it waits up to --batch-delay-ms for the rest),
  decodes, and scores the batch with one image-encoder call and one aggregator call
  (streaming.StreamingScorer).
- The publisher thread sends the answers in arrival order while the worker runs the next
  batch (publishing is a sixth of a busy worker's time otherwise).
- One thread answers `score` queries and one `status` queries, so a long video never
  delays a status reply, and neither delays rewards.
- The model thread (follower.ModelFollower) fetches announced checkpoints, verifies and loads
  them in the background; the worker swaps the new model in between batches. Episodes keep
  the model they began on.

What the queryables answer is in queries.py, what an observation's bytes mean in wire.py;
this module is intake, batching and answering. The server is handed its Zenoh session and
its first model, so tests give it small ones.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import logging
import os
import queue
import socket
import threading
import time

import zenoh

from vlc_client import keys
from vlc_client.proto import ErrorCode
from vlc_service import checkpoint_bus
from vlc_service.episodes import FinishedEpisode, encode_episode
from vlc_service.live_view import RewardLog, Step
from vlc_service.server import queries
from vlc_service.server.follower import ModelFollower, bus_loader
from vlc_service.server.shard import PassedOver, Shard, ShardPolicy
from vlc_service.server.stats import ServerStats
from vlc_service.server.wire import Identity, decode_observation, encode_answer, peek_identity
from vlc_service.settings import Batching, WireLimits  # noqa: F401  (Batching re-exported)
from vlc_service.streaming import Limits, LoadedModel, Rejected, Scored, StepInput, StreamingScorer

log = logging.getLogger("vlc.server")

# Past this many times --max-queue waiting, arrivals are dropped unanswered (counted).
HARD_QUEUE_FACTOR = 8


@dataclasses.dataclass(frozen=True)
class Arrival:
    actor_id: str
    payload: bytes | None  # None: too large or no room, answered from `identity` alone
    t_ns: int
    identity: Identity | None = None
    rejection: Rejected | None = None


class CriticServer:
    def __init__(
        self,
        session: zenoh.Session,
        model: LoadedModel,
        *,
        namespace: str = keys.DEFAULT_NAMESPACE,
        server_id: str | None = None,
        limits: Limits | None = None,
        batching: Batching | None = None,
        wire: WireLimits | None = None,
        follow_models: bool = True,
        rerun: RewardLog | None = None,
        device: str = "cpu",
        shard: ShardPolicy | None = None,
        publish_episodes: bool = False,
        clip_path: str | None = None,
    ) -> None:
        self.session = session
        self.namespace = keys.check_name(namespace, "namespace")
        self.server_id = keys.check_name(server_id or default_server_id(), "server id")
        if publish_episodes and model.feature_spec is None:
            raise ValueError(
                f"--publish-episodes needs a model with a frozen image tower; {model.version} has none "
                f"({model.model.config.image_encoder!r})"
            )
        self.scorer = StreamingScorer(model, limits or Limits(), keep_episodes=publish_episodes)
        self.publish_episodes = publish_episodes
        self.episodes_published = 0
        self.episode_bytes = 0
        self.batching = batching = batching or Batching()
        wire = wire or WireLimits()
        self.max_payload_bytes, self.max_score_frames = wire.max_payload_bytes, wire.max_score_frames
        self.follow_models = follow_models
        self.rerun = rerun
        self.device = device
        self.shard: ShardPolicy = shard or Shard()
        self.stats = ServerStats()
        # Unbounded as a queue, bounded in what it holds: past max_queue, arrivals are queued
        # as image-less records that become OVERLOADED Errors (so order per episode holds).
        self._intake: queue.Queue[Arrival] = queue.Queue()
        # Answers, worker -> publisher thread (bounded by the batches in flight: the worker
        # produces at most one answer per arrival it took).
        self._outbox: queue.Queue = queue.Queue()
        self._score_queries: queue.Queue = queue.Queue(maxsize=16)
        self._status_queries: queue.Queue = queue.Queue(maxsize=64)
        self.follower = ModelFollower(
            current=lambda: self.scorer.model,
            # Announced clip checkpoints load with this server's CLIP directory: the one it was
            # told (vlc-server --clip-path), else the one its current model uses.
            load=bus_loader(
                session, self.namespace, device, model.inference, clip_path or model.model.config.clip_path or None
            ),  # fmt: skip
            latest=functools.partial(checkpoint_bus.latest, session, self.namespace, timeout=1.0),
            on_event=self._event,
        )
        self._publishers: collections.OrderedDict[str, tuple[zenoh.Publisher, zenoh.Publisher]] = (
            collections.OrderedDict()
        )
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._entities: list = []

    # -- life cycle -------------------------------------------------------------------------

    @property
    def model_version(self) -> str:
        return self.scorer.model.version

    def start(self) -> CriticServer:
        s, ns = self.session, self.namespace
        self.scorer.model.warm_up()  # before the token: the first actor must not wait for lazy loading
        self._entities = self.shard.start(s, ns, self.server_id, self._take_back)  # before any observation
        self._entities += [
            s.declare_subscriber(keys.obs_all(ns), self._on_observation),
            # complete: a score query goes to one replica, not to all of them (Zenoh's BEST_MATCHING)
            s.declare_queryable(keys.score(ns), lambda q: _offer(self._score_queries, q), complete=True),
            s.declare_queryable(keys.status(ns), lambda q: _offer(self._status_queries, q)),
        ]
        loops = [
            (self._batch_loop, "batches"),
            (self._send_loop, "answers"),
            (lambda: self._query_loop(self._score_queries, self._answer_score), "score"),
            (lambda: self._query_loop(self._status_queries, self._answer_status), "status"),
        ]
        if self.follow_models:
            self._entities.append(s.declare_subscriber(keys.model_announce(ns), self.follower.on_announce))
            loops.append((lambda: self.follower.run(self._stop), "models"))
        for target, name in loops:
            thread = threading.Thread(target=target, name=f"vlc-server-{name}", daemon=True)
            thread.start()
            self._threads.append(thread)
        # Last, so a client that sees the token finds everything declared.
        self._entities.append(s.liveliness().declare_token(keys.alive_server(ns, self.server_id)))
        share = f", shard {self.shard}" if self.shard.shared else ""
        log.info("serving %s as %s on namespace %r%s", self.model_version, self.server_id, ns, share)
        return self

    def close(self) -> None:
        for entity in reversed(self._entities):
            try:
                entity.undeclare()
            except Exception:  # the session may already be closed
                pass
        self._entities = []
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=5)
        self._threads = []
        for pair in self._publishers.values():
            for publisher in pair:
                publisher.undeclare()
        self._publishers.clear()
        if self.rerun is not None:
            self.rerun.close()

    def __enter__(self) -> CriticServer:
        return self.start()

    def __exit__(self, *_exc) -> None:
        self.close()

    # -- Zenoh callbacks: copy and queue, nothing else --------------------------------------

    def _on_observation(self, sample: zenoh.Sample) -> None:
        t_ns = time.perf_counter_ns()
        try:
            actor_id = keys.actor_of(str(sample.key_expr))
        except ValueError:
            log.warning("observation on an invalid key %s ignored", sample.key_expr)
            return
        payload = sample.payload.to_bytes()
        if self.shard.shared:
            served_by = peek_identity(actor_id, payload).served_by
            if not self.shard.owns(actor_id, served_by):  # another replica's (see shard.py)
                self.shard.passed_over(actor_id, payload, t_ns, served_by)
                return
        size = len(payload)
        depth = self._intake.qsize()
        if size > self.max_payload_bytes:
            why = f"payload of {size} bytes; the limit is {self.max_payload_bytes} (--max-payload-bytes)"
            rejection = Rejected(ErrorCode.ERROR_CODE_PAYLOAD_TOO_LARGE, why)
        elif depth >= self.batching.max_queue:
            why = f"the server's queue is full ({self.batching.max_queue} observations); send this step again"
            rejection = Rejected(ErrorCode.ERROR_CODE_OVERLOADED, why)
        else:
            self._intake.put(Arrival(actor_id, payload, t_ns))
            return
        if depth >= HARD_QUEUE_FACTOR * self.batching.max_queue:
            self.stats.dropped += 1  # a flood: not even a small record fits any more
            return
        # Answered in arrival order with the others, from a record that holds no image.
        prefix = payload[:4096]
        self._intake.put(Arrival(actor_id, None, t_ns, peek_identity(actor_id, prefix), rejection))

    def _take_back(self, passed: list[PassedOver]) -> None:
        """Observations the shard policy hands back (a Zenoh callback): queued like new ones."""
        for actor_id, payload, t_ns in passed:
            self._intake.put(Arrival(actor_id, payload, t_ns))

    # -- the batch worker -------------------------------------------------------------------

    def _take_batch(self) -> list[Arrival]:
        """What has queued, up to --max-batch; then, while fewer observations than live episodes
        are in hand, wait up to --batch-delay-ms for the others (one stream never waits)."""
        try:
            batch = [self._intake.get(timeout=0.05)]
        except queue.Empty:
            return []
        deadline = time.perf_counter() + self.batching.batch_delay_ms / 1000
        while len(batch) < self.batching.max_batch:
            try:
                batch.append(self._intake.get_nowait())
                continue
            except queue.Empty:
                pass
            left = deadline - time.perf_counter()
            if left <= 0 or len(batch) >= self.scorer.live_episodes:
                break
            try:
                batch.append(self._intake.get(timeout=left))
            except queue.Empty:
                break
        return batch

    def _batch_loop(self) -> None:
        last_sweep = time.monotonic()
        while not self._stop.is_set():
            model = self.follower.take()
            if model is not None:
                self._swap_in(model)
            batch = self._take_batch()
            if batch:
                try:
                    self._handle(batch)
                except Exception:  # a bug must cost one batch its answers, never the server
                    log.exception("batch of %d failed", len(batch))
            if time.monotonic() - last_sweep > 1.0:
                last_sweep = time.monotonic()
                evicted = self.scorer.evict_idle()
                if evicted:
                    log.info("evicted %d idle episodes", evicted)
                if self.rerun is not None:
                    self.rerun.health(queries.health(self.scorer, self.stats, self._intake.qsize()), self.model_version)

    def _handle(self, batch: list[Arrival]) -> None:
        self.stats.received(len(batch))
        answers: list[tuple[Identity, int, Scored | Rejected | None]] = []
        items: list[StepInput] = []
        for arrival in batch:
            if arrival.payload is None:
                answers.append((arrival.identity, arrival.t_ns, arrival.rejection))
                continue
            identity, decoded = decode_observation(arrival.actor_id, arrival.payload)
            if isinstance(decoded, Rejected):
                answers.append((identity, arrival.t_ns, decoded))
            else:
                answers.append((identity, arrival.t_ns, None))
                items.append(decoded)
        if items:
            self.stats.batch(len(items))
        try:
            scored = list(self.scorer.process(items)) if items else []
        except Exception as err:
            log.exception("scoring a batch of %d failed", len(items))
            failure = Rejected(ErrorCode.ERROR_CODE_INTERNAL, f"the critic failed on this batch: {err}")
            scored = [failure] * len(items)
        outcomes = iter(scored)
        for identity, t_ns, outcome in answers:
            self._outbox.put((identity, t_ns, outcome if outcome is not None else next(outcomes)))
        while self.scorer.finished:  # after its last step's answer
            self._outbox.put((None, 0, self.scorer.finished.popleft()))
        if self.rerun is not None and items:
            self._to_rerun(items, scored)

    def _to_rerun(self, items: list[StepInput], scored: list) -> None:
        rerun = self.rerun
        steps = [
            Step(item.actor_id, item.episode_id, item.step, item.caption, outcome.reward, item.last, item.success,
                 item.frame if rerun.wants_frame(item.step, item.last) else None)
            for item, outcome in zip(items, scored, strict=True)
            if isinstance(outcome, Scored) and (rerun.wants_step(item.step, item.last) or item.success)
        ]  # fmt: skip
        if steps:
            rerun.steps(steps)

    def _send_loop(self) -> None:
        """Publishes answers in the order the worker produced them, while it scores the next batch."""
        while not (self._stop.is_set() and self._outbox.empty()):
            try:
                identity, t_ns, outcome = self._outbox.get(timeout=0.1)
            except queue.Empty:
                continue
            try:
                if identity is None:
                    self._publish_episode(outcome)
                else:
                    self._answer(identity, t_ns, outcome)
            except Exception:  # e.g. the session closed under us at shutdown
                who = identity or outcome
                log.exception("publishing to %s/%s failed", who.actor_id, who.episode_id)

    def _answer(self, who: Identity, t_ns: int, outcome: Scored | Rejected) -> None:
        server_us = min((time.perf_counter_ns() - t_ns) // 1000, 2**32 - 1)
        ok = isinstance(outcome, Scored)
        self.stats.answered(server_us, ok=ok)  # counted first: a status query may follow the answer
        self._publishers_of(who.actor_id)[0 if ok else 1].put(encode_answer(who, outcome, server_us, self.server_id))
        if not ok:
            log.debug("error to %s/%s step %d: %s", who.actor_id, who.episode_id, who.step, outcome.message)

    def _publish_episode(self, episode: FinishedEpisode) -> None:
        """A finished episode for the closed loop (vlc-loop), once its last answer is out."""
        payload = encode_episode(episode, self.server_id)
        key = keys.loop_episode(self.namespace, episode.actor_id)
        self.session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
        self.episodes_published += 1
        self.episode_bytes += len(payload)

    def _publishers_of(self, actor_id: str) -> tuple[zenoh.Publisher, zenoh.Publisher]:
        """(reward, error) publishers of one actor, declared together before either is used:
        a publisher declared in the middle of a stream can deliver its first sample late, which
        would put a Reward behind the Errors that followed it."""
        pair = self._publishers.get(actor_id)
        if pair is None:
            # BLOCK: an answer is never dropped for congestion (this runs on our thread, not Zenoh's).
            block = zenoh.CongestionControl.BLOCK
            pair = (
                self.session.declare_publisher(keys.reward(self.namespace, actor_id), congestion_control=block),
                self.session.declare_publisher(keys.error(self.namespace, actor_id), congestion_control=block),
            )
            self._publishers[actor_id] = pair
            while len(self._publishers) > self.scorer.limits.max_episodes + 64:
                for publisher in self._publishers.popitem(last=False)[1]:
                    publisher.undeclare()
        self._publishers.move_to_end(actor_id)
        return pair

    # -- queries ----------------------------------------------------------------------------

    def _query_loop(self, source: queue.Queue, answer) -> None:
        while not self._stop.is_set():
            try:
                query = source.get(timeout=0.1)
            except queue.Empty:
                continue
            try:
                answer(query)
            except Exception:
                log.exception("query on %s failed", query.key_expr)
            finally:
                query.drop()

    def _answer_status(self, query: zenoh.Query) -> None:
        serving = queries.Serving(self.server_id, self.device, self.max_payload_bytes)
        status = queries.status(serving, self.scorer, self.stats, self._intake.qsize())
        query.reply(query.key_expr, status.SerializeToString())

    def _answer_score(self, query: zenoh.Query) -> None:
        payload = query.payload.to_bytes() if query.payload is not None else b""
        reply = queries.score(payload, self.scorer.model, self.max_score_frames)
        query.reply(query.key_expr, reply.SerializeToString())

    # -- hot-swap ---------------------------------------------------------------------------

    def _swap_in(self, model: LoadedModel) -> None:
        old = self.scorer.model.version
        self.scorer.swap(model)
        self.stats.swaps += 1
        self._event(f"model {old} -> {model.version}")

    def _event(self, text: str) -> None:
        if self.rerun is not None:
            self.rerun.event(text)


def default_server_id() -> str:
    return f"{socket.gethostname()}-{os.getpid()}"


def _offer(target: queue.Queue, query: zenoh.Query) -> None:
    try:  # never block Zenoh's thread: an unanswered query times out at the querier
        target.put_nowait(query)
    except queue.Full:
        log.warning("query on %s dropped: %d waiting", query.key_expr, target.qsize())
