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
- The model thread fetches announced checkpoints, verifies and loads them in the background;
  the worker swaps the new model in between batches. Episodes keep the model they began on.

The server is handed its Zenoh session and its first model, so tests give it small ones.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import logging
import os
import queue
import socket
import tempfile
import threading
import time

import numpy as np
import zenoh

from vlc_client import codec, keys
from vlc_client.proto import (
    CheckpointAnnounce,
    Error,
    ErrorCode,
    Reward,
    ScoreReply,
    ScoreRequest,
    Status,
)
from vlc_service import checkpoint, checkpoint_bus
from vlc_service.rerun_log import RewardLog, Step
from vlc_service.server.shard import Shard
from vlc_service.server.stats import ServerStats
from vlc_service.server.wire import Identity, decode_observation, peek_identity
from vlc_service.streaming import Limits, LoadedModel, Rejected, Scored, StepInput, StreamingScorer

log = logging.getLogger("vlc.server")

# Past this many times --max-queue waiting, arrivals are dropped unanswered (counted).
HARD_QUEUE_FACTOR = 8


@dataclasses.dataclass(frozen=True)
class Batching:
    """How observations of different streams are grouped into one model call."""

    max_batch: int = 64
    """Most observations per model call."""
    batch_delay_ms: float = 2.0
    """Wait up to this long for more observations while fewer are in hand than episodes are live (0: never wait)."""
    max_queue: int = 4096
    """Observations waiting at most; beyond it each gets an OVERLOADED Error."""

    def __post_init__(self) -> None:
        if self.max_batch < 1 or self.max_queue < 1 or self.batch_delay_ms < 0:
            raise ValueError(f"batching limits must be positive, got {self}")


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
        max_payload_bytes: int = 1 << 20,
        max_score_frames: int = 2000,
        follow_models: bool = True,
        rerun: RewardLog | None = None,
        device: str = "cpu",
        shard: Shard | None = None,
    ) -> None:
        self.session = session
        self.namespace = keys.check_name(namespace, "namespace")
        self.server_id = keys.check_name(server_id or default_server_id(), "server id")
        self.scorer = StreamingScorer(model, limits or Limits())
        self.batching = batching = batching or Batching()
        self.max_payload_bytes = max_payload_bytes
        self.max_score_frames = max_score_frames
        self.follow_models = follow_models
        self.rerun = rerun
        self.device = device
        self.shard = shard or Shard()
        self.stats = ServerStats()
        # Unbounded as a queue, bounded in what it holds: past max_queue, arrivals are queued
        # as image-less records that become OVERLOADED Errors (so order per episode holds).
        self._intake: queue.Queue[Arrival] = queue.Queue()
        # Answers, worker -> publisher thread (bounded by the batches in flight: the worker
        # produces at most one answer per arrival it took).
        self._outbox: queue.Queue = queue.Queue()
        self._score_queries: queue.Queue = queue.Queue(maxsize=16)
        self._status_queries: queue.Queue = queue.Queue(maxsize=64)
        self._announces: queue.Queue[bytes] = queue.Queue(maxsize=16)
        self._next_model: LoadedModel | None = None
        self._known_versions = {model.version}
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
        self._entities = [
            s.declare_subscriber(keys.obs_all(ns), self._on_observation),
            # complete: a score query goes to one replica, not to all of them (Zenoh's BEST_MATCHING)
            s.declare_queryable(keys.score(ns), lambda q: _offer(self._score_queries, q), complete=True),
            s.declare_queryable(keys.status(ns), lambda q: _offer(self._status_queries, q)),
        ]
        if self.follow_models:
            self._entities.append(s.declare_subscriber(keys.model_announce(ns), self._on_announce))
        for target, name in (
            (self._batch_loop, "batches"),
            (self._send_loop, "answers"),
            (lambda: self._query_loop(self._score_queries, self._answer_score), "score"),
            (lambda: self._query_loop(self._status_queries, self._answer_status), "status"),
            (self._model_loop, "models"),
        ):
            thread = threading.Thread(target=target, name=f"vlc-server-{name}", daemon=True)
            thread.start()
            self._threads.append(thread)
        # Last, so a client that sees the token finds everything declared.
        self._entities.append(s.liveliness().declare_token(keys.alive_server(ns, self.server_id)))
        share = "" if self.shard.count == 1 else f", shard {self.shard}"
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
        if not self.shard.owns(actor_id):
            return  # another replica's actor (see shard.py)
        size = len(sample.payload)
        depth = self._intake.qsize()
        if size > self.max_payload_bytes:
            why = f"payload of {size} bytes; the limit is {self.max_payload_bytes} (--max-payload-bytes)"
            rejection = Rejected(ErrorCode.ERROR_CODE_PAYLOAD_TOO_LARGE, why)
        elif depth >= self.batching.max_queue:
            why = f"the server's queue is full ({self.batching.max_queue} observations); send this step again"
            rejection = Rejected(ErrorCode.ERROR_CODE_OVERLOADED, why)
        else:
            self._intake.put(Arrival(actor_id, sample.payload.to_bytes(), t_ns))
            return
        if depth >= HARD_QUEUE_FACTOR * self.batching.max_queue:
            self.stats.dropped += 1  # a flood: not even a small record fits any more
            return
        # Answered in arrival order with the others, from a record that holds no image.
        prefix = sample.payload.to_bytes()[:4096]
        self._intake.put(Arrival(actor_id, None, t_ns, peek_identity(actor_id, prefix), rejection))

    def _on_announce(self, sample: zenoh.Sample) -> None:
        try:
            self._announces.put_nowait(sample.payload.to_bytes())
        except queue.Full:
            log.warning("checkpoint announcement dropped: %d waiting", self._announces.qsize())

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
            if self._next_model is not None:
                self._swap_in(self._next_model)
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
                    self.rerun.health(self._health(), self.model_version)

    def _handle(self, batch: list[Arrival]) -> None:
        self.stats.received(len(batch))
        answers: list[tuple[Identity, int, Scored | Rejected | None]] = []
        items: list[StepInput] = []
        flags: list[bool | None] = []  # each item's success flag, for the live view
        for arrival in batch:
            if arrival.payload is None:
                answers.append((arrival.identity, arrival.t_ns, arrival.rejection))
                continue
            identity, decoded, obs = decode_observation(arrival.actor_id, arrival.payload)
            if isinstance(decoded, Rejected):
                answers.append((identity, arrival.t_ns, decoded))
            else:
                answers.append((identity, arrival.t_ns, None))
                items.append(decoded)
                flags.append(obs.success if obs.HasField("success") else None)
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
        if self.rerun is not None and items:
            self._to_rerun(items, flags, scored)

    def _to_rerun(self, items: list[StepInput], flags: list[bool | None], scored: list) -> None:
        rerun = self.rerun
        steps = [
            Step(item.actor_id, item.episode_id, item.step, item.caption, outcome.reward, item.last, flag,
                 item.frame if rerun.wants_frame(item.step, item.last) else None)
            for item, flag, outcome in zip(items, flags, scored, strict=True)
            if isinstance(outcome, Scored) and (rerun.wants_step(item.step, item.last) or flag)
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
                self._answer(identity, t_ns, outcome)
            except Exception:  # e.g. the session closed under us at shutdown
                log.exception("publishing the answer to %s/%s failed", identity.actor_id, identity.episode_id)

    def _answer(self, who: Identity, t_ns: int, outcome: Scored | Rejected) -> None:
        server_us = min((time.perf_counter_ns() - t_ns) // 1000, 2**32 - 1)
        if isinstance(outcome, Scored):
            message = Reward(
                actor_id=who.actor_id,
                episode_id=who.episode_id,
                step=who.step,
                reward=outcome.reward,
                score=outcome.score,
                model_version=outcome.model_version,
                stamp_ns=who.stamp_ns,
                server_us=server_us,
            )
            self.stats.answered(server_us, ok=True)  # counted first: a status query may follow the answer
            self._publishers_of(who.actor_id)[0].put(message.SerializeToString())
        else:
            message = Error(
                actor_id=who.actor_id,
                episode_id=who.episode_id,
                step=who.step,
                code=outcome.code,
                message=outcome.message,
                stamp_ns=who.stamp_ns,
            )
            self.stats.answered(server_us, ok=False)
            self._publishers_of(who.actor_id)[1].put(message.SerializeToString())
            log.debug("error to %s/%s step %d: %s", who.actor_id, who.episode_id, who.step, outcome.message)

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

    def _health(self) -> dict[str, float]:
        stats = self.stats
        return {
            "mean_batch_size": round(stats.mean_batch(), 2),
            "queue_depth": self._intake.qsize(),
            "latency_p50_ms": round(stats.latency_ms(50), 2),
            "latency_p99_ms": round(stats.latency_ms(99), 2),
            "live_episodes": self.scorer.live_episodes,
            "observations": stats.observations,
            "errors": stats.errors,
        }

    def _answer_status(self, query: zenoh.Query) -> None:
        stats = self.stats
        status = Status(
            server_id=self.server_id,
            model_version=self.model_version,
            device=self.device,
            live_episodes=self.scorer.live_episodes,
            queue_depth=self._intake.qsize(),
            observations=stats.observations,
            rewards=stats.rewards,
            errors=stats.errors,
            latency_p50_ms=stats.latency_ms(50),
            latency_p99_ms=stats.latency_ms(99),
            uptime_s=stats.uptime_s,
            mean_batch_size=stats.mean_batch(),
            state_bytes=self.scorer.feature_bytes(),
            dropped=stats.dropped,
            render_json=json.dumps(self.scorer.model.config.get("render") or {}, sort_keys=True),
        )
        query.reply(query.key_expr, status.SerializeToString())

    def _answer_score(self, query: zenoh.Query) -> None:
        t0 = time.perf_counter_ns()
        model = self.scorer.model
        reply = ScoreReply(model_version=model.version)
        try:
            frames, caption = self._score_input(query, model)
            scores = model.score_video(frames, caption)
            if not np.isfinite(scores).all():
                raise _BadRequest(ErrorCode.ERROR_CODE_NON_FINITE, "the critic gave a non-finite score")
            reply.scores.extend(scores.tolist())
            reply.rewards.extend((scores - scores[0]).tolist())
        except _BadRequest as bad:
            reply.error.CopyFrom(Error(code=bad.code, message=bad.message))
        reply.server_us = min((time.perf_counter_ns() - t0) // 1000, 2**32 - 1)
        query.reply(query.key_expr, reply.SerializeToString())

    def _score_input(self, query: zenoh.Query, model: LoadedModel) -> tuple[np.ndarray, str]:
        payload = query.payload.to_bytes() if query.payload is not None else b""
        size = model.image_size
        limit = self.max_score_frames * (3 * size * size + 256) + 4096  # the largest valid request, and a margin
        if len(payload) > limit:
            why = f"score request of {len(payload)} bytes; {self.max_score_frames} frames of {size}x{size} take {limit}"
            raise _BadRequest(ErrorCode.ERROR_CODE_PAYLOAD_TOO_LARGE, why)
        request = ScoreRequest()
        try:
            request.ParseFromString(payload)
        except Exception:
            raise _BadRequest(ErrorCode.ERROR_CODE_UNDECODABLE, "the query payload is not a ScoreRequest") from None
        if not request.caption:
            raise _BadRequest(ErrorCode.ERROR_CODE_MISSING_CAPTION, "the score request has no caption")
        if not 1 <= len(request.frames) <= self.max_score_frames:
            why = f"{len(request.frames)} frames; a score request takes 1-{self.max_score_frames}"
            raise _BadRequest(ErrorCode.ERROR_CODE_BAD_REQUEST, why)
        frames = []
        for t, image in enumerate(request.frames):
            try:
                frame = codec.decode_rgb8(image)
            except ValueError as err:
                raise _BadRequest(ErrorCode.ERROR_CODE_BAD_IMAGE, f"frame {t}: {err}") from None
            if frame.shape != (size, size, 3):
                why = f"frame {t} is {frame.shape[0]}x{frame.shape[1]}; the model takes {size}x{size}"
                raise _BadRequest(ErrorCode.ERROR_CODE_BAD_IMAGE, why)
            frames.append(frame)
        return np.stack(frames), request.caption

    # -- hot-swap ---------------------------------------------------------------------------

    def _model_loop(self) -> None:
        if self.follow_models:  # a late joiner still gets the latest announced model
            try:
                announce = checkpoint_bus.latest(self.session, self.namespace, timeout=1.0)
            except Exception as err:
                announce = None
                log.warning("asking for the latest model failed: %s", err)
            if announce is not None:
                self._consider(announce)
        while not self._stop.is_set():
            try:
                payload = self._announces.get(timeout=0.1)
            except queue.Empty:
                continue
            announce = CheckpointAnnounce()
            try:
                announce.ParseFromString(payload)
            except Exception:
                log.warning("ignored an undecodable checkpoint announcement (%d bytes)", len(payload))
                continue
            self._consider(announce)

    def _consider(self, announce: CheckpointAnnounce) -> None:
        if announce.version in self._known_versions:
            return
        try:
            model = self._fetch_and_load(announce)
        except (checkpoint_bus.FetchError, checkpoint.CheckpointError, ValueError) as err:
            log.error("rejected checkpoint %s from %s: %s", announce.version, announce.source or "?", err)
            self._event(f"rejected {announce.version}: {err}")
            return
        self._known_versions.add(announce.version)
        self._next_model = model
        log.info("loaded checkpoint %s from %s; new episodes use it", model.version, announce.source or "?")

    def _fetch_and_load(self, announce: CheckpointAnnounce) -> LoadedModel:
        current = self.scorer.model
        try:
            config = json.loads(announce.config_json)
        except ValueError:
            raise checkpoint_bus.FetchError("the announced config.json is not JSON") from None
        _check_compatible(config, current)
        with tempfile.TemporaryDirectory(prefix="vlc-server-model-") as tmp:
            checkpoint_bus.fetch(self.session, self.namespace, announce, tmp)
            model, loaded_config = checkpoint.load(tmp, device=self.device)
        loaded = LoadedModel(model, loaded_config["version"], loaded_config)
        loaded.warm_up()
        return loaded

    def _swap_in(self, model: LoadedModel) -> None:
        old = self.scorer.model.version
        self.scorer.swap(model)
        self._next_model = None
        self.stats.swaps += 1
        self._event(f"model {old} -> {model.version}")

    def _event(self, text: str) -> None:
        if self.rerun is not None:
            self.rerun.event(text)


class _BadRequest(Exception):
    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code, self.message = code, message


def default_server_id() -> str:
    return f"{socket.gethostname()}-{os.getpid()}"


def _offer(target: queue.Queue, query: zenoh.Query) -> None:
    try:  # never block Zenoh's thread: an unanswered query times out at the querier
        target.put_nowait(query)
    except queue.Full:
        log.warning("query on %s dropped: %d waiting", query.key_expr, target.qsize())


def _check_compatible(config: dict, current: LoadedModel) -> None:
    """A new checkpoint must take the frames the actors already send."""
    model = config.get("model") if isinstance(config, dict) else None
    if not isinstance(model, dict):
        raise checkpoint_bus.FetchError("the announced config.json has no 'model' section")
    size = model.get("image_size")
    if size != current.image_size:
        raise checkpoint_bus.FetchError(f"it takes {size}px frames; the actors send {current.image_size}px")
    frames = model.get("max_frames")
    if frames != current.frames:
        raise checkpoint_bus.FetchError(f"it sees {frames} frames per window; serving {current.frames}")
    render, serving = config.get("render"), current.config.get("render")
    if render is not None and serving is not None and render != serving:
        raise checkpoint_bus.FetchError(f"it was trained on renders {render}; the actors render {serving}")
