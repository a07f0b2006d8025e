"""vlc-record: write the episodes streamed on the bus as a vlc-datagen dataset.

Subscribes to every actor's Observations (vlc/<ns>/obs/*), assembles each (actor, episode)
from step 0 to its `last` step, and appends it to OUT in the dataset format vlc-train reads:
RL rollouts (mostly failures) become extra negatives, real-robot streams become training data.

    vlc-record --out data/rollouts                      # until Ctrl-C
    vlc-train --data data/mw50-train data/rollouts --out runs/train-plus-rollouts

What is recorded: the frames as sent, every step (frame_stride 1), the caption, and the
success flag the actor sent with each step; the task is the Meta-World task of that caption
("other" when it is none). Actions, dense rewards and simulator states never cross the bus:
they are stored as NaN / empty arrays. Frames must match the render spec of the data they will
join, which is taken from the server's status (or --render).

Never silently mixed in: an episode seen from its middle (the recorder joined late) is not
recorded at all; one that stops before its `last` step (a missing or repeated step, a caption
change, --max-episode-steps, idle for --episode-timeout-s, or still open when the recorder
stops) is written with `cut: true`, and vlc-train leaves cut episodes out.

Bounded: at most --max-open-episodes are assembled at once (beyond that new episodes are not
recorded, and counted), each of at most --max-episode-steps frames; Zenoh's callback only
queues raw bytes into a bounded queue (when full, samples are dropped, counted, and their
episodes are cut).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import pathlib
import signal
import sys
import threading
import time
from typing import Annotated, Any

import numpy as np
import tyro
import zenoh

from vlc_client import codec, keys
from vlc_client.bus import DEFAULT_ENDPOINT, BusConfig, open_session
from vlc_client.inbox import BoundedInbox
from vlc_client.proto import Observation
from vlc_client.render_spec import RenderSpec
from vlc_client.server_process import query_status
from vlc_client.tasks import MW50, caption_of
from vlc_trainer import __version__, entrypoint
from vlc_trainer.data import DatasetError, EpisodeRecord
from vlc_trainer.data.dataset import DatasetWriter
from vlc_trainer.data.episode import STATE_KEYS, write_episode

log = logging.getLogger("vlc.record")
POLICY = "bus"
IGNORED_MAX = 100_000  # episodes remembered as not recorded
TASK_OF_CAPTION = {caption_of(task): task for task in MW50}


@dataclasses.dataclass(frozen=True)
class Args:
    out: pathlib.Path
    """Dataset directory to create or extend (vlc-datagen format)."""
    namespace: str = keys.DEFAULT_NAMESPACE
    """Bus namespace to record (vlc/<ns>/obs/*)."""
    actors: str = "*"
    """Which actors: a Zenoh key-expression chunk, e.g. * (all) or reach-v3-$* (Zenoh's in-chunk wildcard)."""
    render: str = ""
    """Render spec of the frames as JSON (camera, width, height, ...); empty: ask the server's status."""
    max_open_episodes: int = 32
    """Episodes assembled at once; more are not recorded (memory: this x --max-episode-steps frames)."""
    max_episode_steps: int = 1000
    """Frames per episode at most; a longer episode is written cut at this length."""
    episode_timeout_s: float = 60.0
    """An episode with no new step for this long is written cut."""
    max_queue: int = 4096
    """Observations waiting to be assembled; beyond it they are dropped (and their episodes cut)."""
    duration_s: float = 0.0
    """Stop after this many seconds (0: run until Ctrl-C or SIGTERM)."""
    bus: Annotated[BusConfig, tyro.conf.OmitArgPrefixes] = BusConfig()
    """Where to join the bus (no --listen, --connect or --zenoh-config: connect to tcp/127.0.0.1:7447)."""

    def __post_init__(self) -> None:
        for name in ("max_open_episodes", "max_episode_steps", "max_queue"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        if self.max_episode_steps < 2:
            raise ValueError("--max-episode-steps must be >= 2: an episode needs a first and a last frame")
        if self.episode_timeout_s <= 0 or self.duration_s < 0:
            raise ValueError("--episode-timeout-s must be > 0 and --duration-s >= 0")
        keys.obs_matching(self.namespace, self.actors)  # the namespace and the actors pattern, or ValueError


@dataclasses.dataclass
class OpenEpisode:
    actor_id: str
    episode_id: str
    caption: str
    frames: list[np.ndarray] = dataclasses.field(default_factory=list)
    success: list[bool] = dataclasses.field(default_factory=list)
    last_seen: float = 0.0


@dataclasses.dataclass
class Counts:
    recorded: int = 0
    cut: int = 0
    joined_late: int = 0
    over_capacity: int = 0
    dropped_samples: int = 0
    undecodable: int = 0
    too_short: int = 0


class EpisodeAssembler:
    """Observations in, finished episodes out; no bus, no disk (the rules of the module doc)."""

    def __init__(self, render: dict[str, Any], max_open: int, max_steps: int, timeout_s: float) -> None:
        self.size = (int(render["height"]), int(render["width"]))
        self.max_open, self.max_steps, self.timeout_s = max_open, max_steps, timeout_s
        self.open: dict[tuple[str, str], OpenEpisode] = {}
        self.ignored: dict[tuple[str, str], float] = {}  # episodes not recorded, until they go quiet
        self.counts = Counts()

    def feed(self, obs: Observation, now: float) -> list[tuple[OpenEpisode, str]]:
        """Returns the episodes this observation finishes, each with "" (complete) or why it was cut."""
        key = (obs.actor_id, obs.episode_id)
        if key in self.ignored:
            self.ignored[key] = now
            return []
        episode = self.open.get(key)
        if episode is None:
            return self._start(key, obs, now)
        episode.last_seen = now
        problem, frame = self._check(episode, obs)
        if problem:
            self._ignore(key, now)
            return [(self.open.pop(key), problem)]
        self._append(episode, obs, frame)
        if obs.last:
            return [(self.open.pop(key), "")]
        if len(episode.frames) >= self.max_steps:
            self._ignore(key, now)
            return [(self.open.pop(key), f"longer than --max-episode-steps {self.max_steps}")]
        return []

    def expire(self, now: float) -> list[tuple[OpenEpisode, str]]:
        quiet = [k for k, e in self.open.items() if now - e.last_seen > self.timeout_s]
        for key in [k for k, t in self.ignored.items() if now - t > self.timeout_s]:
            del self.ignored[key]
        return [(self.open.pop(k), f"no step for {self.timeout_s:g} s") for k in quiet]

    def close(self) -> list[tuple[OpenEpisode, str]]:
        done = [(e, "still open when the recorder stopped") for e in self.open.values()]
        self.open.clear()
        return done

    def cut_by_drops(self) -> list[tuple[OpenEpisode, str]]:
        """Samples were dropped: any open episode may have lost one, so all are cut now."""
        done = [(e, "observations dropped (the recorder's queue was full)") for e in self.open.values()]
        for key in self.open:
            self.ignored[key] = time.monotonic()
        self.open.clear()
        return done

    def _start(self, key, obs: Observation, now: float) -> list:
        if obs.step != 0:
            self.counts.joined_late += 1
            self._ignore(key, now)
            return []
        if len(self.open) >= self.max_open:
            self.counts.over_capacity += 1
            self._ignore(key, now)
            return []
        episode = OpenEpisode(obs.actor_id, obs.episode_id, obs.caption, last_seen=now)
        problem, frame = self._check(episode, obs)
        if problem:
            self.counts.undecodable += 1
            self._ignore(key, now)
            return []
        self._append(episode, obs, frame)
        self.open[key] = episode
        return [(self.open.pop(key), "")] if obs.last else []

    def _check(self, episode: OpenEpisode, obs: Observation) -> tuple[str, np.ndarray | None]:
        """("", the frame) when the observation continues the episode, else (why not, None)."""
        if obs.step != len(episode.frames):
            return f"step {obs.step} after step {len(episode.frames) - 1}", None
        if obs.caption != episode.caption:
            return f"caption changed to {obs.caption!r}", None
        try:
            frame = codec.decode_rgb8(obs.image)  # (H, W, 3) uint8
        except ValueError as err:
            return f"step {obs.step}: {err}", None
        if frame.shape[:2] != self.size:
            h, w = self.size
            return f"step {obs.step}: {frame.shape[0]}x{frame.shape[1]} frame, the data is {h}x{w}", None
        return "", frame

    def _append(self, episode: OpenEpisode, obs: Observation, frame: np.ndarray) -> None:
        episode.frames.append(np.array(frame))  # a copy: the decoded view shares the payload's buffer
        episode.success.append(bool(obs.success) if obs.HasField("success") else False)

    def _ignore(self, key, now: float) -> None:
        self.ignored[key] = now
        while len(self.ignored) > IGNORED_MAX:  # bounded: forget the oldest
            del self.ignored[next(iter(self.ignored))]


def episode_arrays(episode: OpenEpisode) -> dict[str, np.ndarray]:
    F = len(episode.frames)  # frames; env steps T = F - 1
    T = F - 1
    arrays = {
        "frames": np.stack(episode.frames),  # (F, H, W, 3) uint8
        "frame_steps": np.arange(F, dtype=np.int32),  # (F,): every step was sent
        "actions": np.full((T, 4), np.nan, np.float32),  # (T, 4): not on the bus
        "rewards": np.full((T,), np.nan, np.float32),  # (T,): not on the bus
        "success": np.array(episode.success, dtype=bool),  # (T + 1,)
    }
    empty = {"qpos": (T + 1, 0), "qvel": (T + 1, 0), "mocap_pos": (T + 1, 0, 3), "mocap_quat": (T + 1, 0, 4)}
    arrays.update({k: np.zeros(empty[k]) for k in STATE_KEYS})  # no simulator state on the bus
    return arrays


class EpisodeSink:
    """Writes finished episodes into the dataset, numbering them per task."""

    def __init__(self, out: pathlib.Path, render: dict[str, Any], namespace: str, counts: Counts) -> None:
        info = {"created_by": f"vlc-record {__version__}", "render": render, "frame_stride": 1, "source": "bus"}
        self.writer = DatasetWriter(out, info)
        self.render, self.namespace, self.counts = render, namespace, counts
        self.next_index: dict[str, int] = {}
        for record in self.writer.records.values():
            if record.policy == POLICY:
                self.next_index[record.task] = max(self.next_index.get(record.task, 0), record.index + 1)

    def write(self, episode: OpenEpisode, cut_reason: str) -> EpisodeRecord | None:
        if len(episode.frames) < 2:
            self.counts.too_short += 1
            return None
        task = TASK_OF_CAPTION.get(episode.caption, "other")
        index = self.next_index.get(task, 0)
        self.next_index[task] = index + 1
        arrays = episode_arrays(episode)
        success = arrays["success"]
        hits = np.flatnonzero(success)
        record = EpisodeRecord(
            id=f"{task}/{POLICY}-{index}", file=f"episodes/{task}/{POLICY}-{index}.npz", task=task,
            caption=episode.caption, policy=POLICY, index=index, success=bool(success[-1]),
            length=len(episode.frames) - 1, first_success_step=int(hits[0]) if hits.size else None,
            n_frames=len(episode.frames), frame_stride=1, camera=self.render.get("camera", ""),
            width=int(self.render["width"]), height=int(self.render["height"]), seed=0, scene_mt1_seed=-1,
            scene_index=-1, source=f"vlc/{self.namespace}/{episode.actor_id}/{episode.episode_id}",
            cut=bool(cut_reason),
        )  # fmt: skip
        digest = write_episode(self.writer.root / record.file, record, arrays)
        record = dataclasses.replace(record, sha256=digest)
        self.writer.append(record)
        if cut_reason:
            self.counts.cut += 1
            log.info("wrote %s cut (%s): %s", record.id, cut_reason, record.source)
        else:
            self.counts.recorded += 1
            log.info("wrote %s (%d steps, success %s): %s", record.id, record.length, record.success, record.source)
        return record


class Recorder:
    """The bus side: subscribe, queue without blocking Zenoh, assemble and write on one thread."""

    def __init__(self, session: zenoh.Session, args: Args, render: dict[str, Any]) -> None:
        self.session, self.args = session, args
        self.assembler = EpisodeAssembler(render, args.max_open_episodes, args.max_episode_steps,
                                          args.episode_timeout_s)  # fmt: skip
        self.sink = EpisodeSink(args.out, render, args.namespace, self.assembler.counts)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="vlc-record", daemon=True)
        self._inbox = BoundedInbox(session, keys.obs_matching(args.namespace, args.actors), args.max_queue)
        self._dropped_seen = 0

    @property
    def counts(self) -> Counts:
        return self.assembler.counts

    def start(self) -> Recorder:
        self._thread.start()
        return self

    def _run(self) -> None:
        last_expiry = time.monotonic()
        while not self._stop.is_set() or not self._inbox.empty():
            payload = self._inbox.get(timeout=0.1)
            now = time.monotonic()
            dropped = self._inbox.dropped - self._dropped_seen  # the inbox only ever adds to its count
            if dropped:
                self.counts.dropped_samples += dropped
                self._dropped_seen += dropped
                self._write(self.assembler.cut_by_drops())
            if payload is not None:
                obs = Observation()
                try:
                    obs.ParseFromString(payload)
                except Exception:
                    self.counts.undecodable += 1
                    continue
                self._write(self.assembler.feed(obs, now))
            if now - last_expiry > 1.0:
                self._write(self.assembler.expire(now))
                last_expiry = now

    def _write(self, finished: list[tuple[OpenEpisode, str]]) -> None:
        for episode, reason in finished:
            try:
                self.sink.write(episode, reason)
            except (OSError, DatasetError) as err:
                log.error("could not write episode %s/%s: %s", episode.actor_id, episode.episode_id, err)

    def close(self) -> Counts:
        self._inbox.close()
        self._stop.set()
        self._thread.join()
        self._write(self.assembler.close())
        return self.counts


def render_of(session: zenoh.Session, args: Args) -> dict[str, Any]:
    """--render, or the render spec in a server's status, whole and checked: frames must match the data they join."""
    if args.render:
        try:
            given = json.loads(args.render)
        except ValueError as err:
            raise ValueError(f"--render is not JSON: {err}") from None
        if not isinstance(given, dict) or not {"width", "height"} <= set(given):
            raise ValueError(f"the render spec needs at least width and height, got {given!r}")
        return RenderSpec.from_dict(given).to_dict()
    status = query_status(session, args.namespace, timeout=5.0)
    if status is None:
        raise ValueError(f"no vlc-server answered on namespace {args.namespace!r}: start one, or give --render")
    spec = RenderSpec.served_in(status)
    if spec is None:
        raise ValueError(f"the vlc-server on namespace {args.namespace!r} serves no render spec: give --render")
    return spec.to_dict()


def main(args: Args) -> dict[str, Any]:
    logging.basicConfig(level="INFO", format="%(asctime)s %(name)s %(levelname)s %(message)s")
    session = open_session(args.bus.or_default(connect=(DEFAULT_ENDPOINT,)))
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        render = render_of(session, args)
        recorder = Recorder(session, args, render).start()
        print(f"vlc-record: recording {keys.obs_matching(args.namespace, args.actors)} into {args.out}; Ctrl-C stops",
              flush=True)  # fmt: skip
        stop.wait(args.duration_s or None)
        counts = recorder.close()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        session.close()
    summary = dataclasses.asdict(counts)
    print("vlc-record: " + ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in summary.items()), flush=True)
    return summary


def cli() -> None:
    entrypoint.run("vlc-record", Args, main, __doc__)


if __name__ == "__main__":
    cli()
    sys.exit(0)
