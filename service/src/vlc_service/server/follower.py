"""Following the checkpoints announced on the bus: which to take, fetching them, the hand-over.

The follower's thread decodes announcements, drops versions it has seen, checks that a new
checkpoint takes the frames the actors already send (image size, window, render spec), and
calls its loader (fetch, verify, load, warm up: seconds, off the batch worker). The worker
calls `take()` between batches and swaps in what it gets, so episodes keep the model they
began on and no batch ever waits for a download.
"""

from __future__ import annotations

import logging
import queue
import tempfile
import threading
from collections.abc import Callable

import zenoh

from vlc_client.proto import CheckpointAnnounce
from vlc_service import checkpoint, checkpoint_bus
from vlc_service.settings import Inference
from vlc_service.streaming import LoadedModel

log = logging.getLogger("vlc.server")

Loader = Callable[[CheckpointAnnounce], LoadedModel]
"""Fetches and loads an announced checkpoint, ready to serve; raises FetchError/CheckpointError."""


class ModelFollower:
    """Announcements in (a Zenoh callback that only queues), the next model out (`take`)."""

    def __init__(
        self,
        current: Callable[[], LoadedModel],
        load: Loader,
        latest: Callable[[], CheckpointAnnounce | None] = lambda: None,
        on_event: Callable[[str], None] = lambda _text: None,
    ) -> None:
        self._current = current
        self._load = load
        self._latest = latest
        self._on_event = on_event
        self._announces: queue.Queue[bytes] = queue.Queue(maxsize=16)
        self._known_versions = {current().version}
        self._next: LoadedModel | None = None
        self._lock = threading.Lock()  # the follower sets _next while the worker takes it

    def on_announce(self, sample: zenoh.Sample) -> None:
        try:
            self._announces.put_nowait(sample.payload.to_bytes())
        except queue.Full:
            log.warning("checkpoint announcement dropped: %d waiting", self._announces.qsize())

    def take(self) -> LoadedModel | None:
        """The model loaded since the last call, if any (called by the batch worker)."""
        with self._lock:
            model, self._next = self._next, None
        return model

    def run(self, stop: threading.Event) -> None:
        """The follower's thread: the latest announced model first (a late joiner gets it), then each new one."""
        try:
            announce = self._latest()
        except Exception as err:
            announce = None
            log.warning("asking for the latest model failed: %s", err)
        if announce is not None:
            self.consider(announce)
        while not stop.is_set():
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
            self.consider(announce)

    def consider(self, announce: CheckpointAnnounce) -> None:
        """Load `announce` for the worker to take, unless it is known or does not fit the actors."""
        if announce.version in self._known_versions:
            return
        try:
            try:
                config = checkpoint.CheckpointConfig.from_json(announce.config_json, "the announced config.json")
            except checkpoint.CheckpointError as err:
                raise checkpoint_bus.FetchError(str(err)) from None
            check_compatible(config, self._current())
            model = self._load(announce)
        except (checkpoint_bus.FetchError, checkpoint.CheckpointError, ValueError) as err:
            log.error("rejected checkpoint %s from %s: %s", announce.version, announce.source or "?", err)
            self._on_event(f"rejected {announce.version}: {err}")
            return
        self._known_versions.add(announce.version)
        with self._lock:
            self._next = model
        log.info("loaded checkpoint %s from %s; new episodes use it", model.version, announce.source or "?")


def bus_loader(
    session: zenoh.Session, namespace: str, device: str, inference: Inference, clip_path: str | None = None
) -> Loader:
    """The loader a server uses: fetch the announced files over the bus, verify, load on `device`
    to run as `inference` says, warm up (a graph of the same tower is reused, not made again).
    `clip_path`: where this server's CLIP weights are (a clip checkpoint trained elsewhere names
    the trainer's directory; its recorded sha256 is still checked)."""

    def load(announce: CheckpointAnnounce) -> LoadedModel:
        with tempfile.TemporaryDirectory(prefix="vlc-server-model-") as tmp:
            checkpoint_bus.fetch(session, namespace, announce, tmp)
            model, config = checkpoint.load(tmp, device=device, clip_path=clip_path)
        loaded = LoadedModel(model, config.version, config, inference=inference)
        loaded.warm_up()
        return loaded

    return load


def check_compatible(config: checkpoint.CheckpointConfig, current: LoadedModel) -> None:
    """A new checkpoint must take the frames the actors already send."""
    render, serving = config.render, current.config.render
    if render.width != current.frame_size:
        raise checkpoint_bus.FetchError(f"it takes {render.width}px frames; the actors send {current.frame_size}px")
    frames = config.model.max_frames
    if frames != current.frames:
        raise checkpoint_bus.FetchError(f"it sees {frames} frames per window; serving {current.frames}")
    if render != serving:
        raise checkpoint_bus.FetchError(f"it was trained on renders {render}; the actors render {serving}")
