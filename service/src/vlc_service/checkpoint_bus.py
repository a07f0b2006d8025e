"""Checkpoints over the bus: announce one, serve its bytes in chunks, fetch and verify it.

    publisher: CheckpointPublisher(session, ns).publish("runs/train/best")
        puts a CheckpointAnnounce on vlc/<ns>/model/announce, answers vlc/<ns>/model/latest
        with it, and serves ChunkRequest -> Chunk on vlc/<ns>/model/chunk;
    receiver:  fetch(session, ns, announce, into=DIR)
        pulls every chunk, checks each file's size and sha256 and the version, and leaves a
        checkpoint directory that `checkpoint.load` reads (which never unpickles).

Only the two files of a checkpoint travel (config.json, model.safetensors): a file name from
the bus never becomes a path of its own.
"""

from __future__ import annotations

import hashlib
import logging
import os
import pathlib
import queue
import socket
import threading
import time

import zenoh

from vlc_client import keys
from vlc_client.proto import CheckpointAnnounce, CheckpointFile, Chunk, ChunkRequest, Error, ErrorCode
from vlc_service import checkpoint

FILES = (checkpoint.CONFIG_FILE, checkpoint.WEIGHTS_FILE)
CHUNK_SIZE = 1 << 20  # 1 MiB per reply: well inside Zenoh's defaults, few round trips for our 2 MB models
MAX_CHECKPOINT_BYTES = 1 << 30

log = logging.getLogger("vlc.checkpoint_bus")


class FetchError(Exception):
    """A checkpoint could not be fetched, or what arrived is not what was announced."""


def describe(directory: str | os.PathLike[str], chunk_size: int = CHUNK_SIZE, source: str = "") -> CheckpointAnnounce:
    """The CheckpointAnnounce of a checkpoint directory (reads its files, checks its version)."""
    directory = pathlib.Path(directory)
    config = checkpoint.read_config(directory)
    version = checkpoint.version_of(directory / checkpoint.WEIGHTS_FILE)
    if config.version not in (None, version):
        raise checkpoint.CheckpointError(f"{directory}: config.json says {config.version}, weights give {version}")
    files = []
    for name in FILES:
        data = (directory / name).read_bytes()
        files.append(CheckpointFile(name=name, size=len(data), sha256=hashlib.sha256(data).hexdigest()))
    return CheckpointAnnounce(
        version=version,
        files=files,
        chunk_size=chunk_size,
        config_json=(directory / checkpoint.CONFIG_FILE).read_text(),
        source=source or f"{socket.gethostname()}:{os.getpid()}",
        stamp_ns=time.time_ns(),
    )


class CheckpointPublisher:
    """Announces checkpoints and serves their bytes until closed (replies run on its own thread)."""

    def __init__(self, session: zenoh.Session, namespace: str, chunk_size: int = CHUNK_SIZE, source: str = ""):
        self.session = session
        self.namespace = namespace
        self.chunk_size = chunk_size
        self.source = source
        self._served: dict[str, tuple[CheckpointAnnounce, dict[str, bytes]]] = {}
        self._latest: CheckpointAnnounce | None = None
        self._queries: queue.Queue = queue.Queue(maxsize=256)
        self._stop = threading.Event()
        self._announcer = session.declare_publisher(
            keys.model_announce(namespace), congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._latest_q = session.declare_queryable(keys.model_latest(namespace), self._enqueue)
        self._chunk_q = session.declare_queryable(keys.model_chunk(namespace), self._enqueue)
        self._thread = threading.Thread(target=self._serve, name="vlc-checkpoint-publisher", daemon=True)
        self._thread.start()

    def _enqueue(self, query: zenoh.Query) -> None:
        try:  # never block Zenoh's thread: a full queue drops the query and the querier times out
            self._queries.put_nowait(query)
        except queue.Full:
            log.warning("checkpoint query dropped: %d queries waiting", self._queries.qsize())

    def publish(self, directory: str | os.PathLike[str], keep: int = 2) -> CheckpointAnnounce:
        """Serve the checkpoint in `directory` and announce it; the last `keep` stay fetchable."""
        announce = describe(directory, self.chunk_size, self.source)
        data = {name: (pathlib.Path(directory) / name).read_bytes() for name in FILES}
        self._served[announce.version] = (announce, data)
        while len(self._served) > keep:
            self._served.pop(next(iter(self._served)))
        self._latest = announce
        self._announcer.put(announce.SerializeToString())
        return announce

    def announce_raw(self, announce: CheckpointAnnounce, data: dict[str, bytes]) -> None:
        """Announce and serve exactly these bytes under this announcement (tests: corrupted publications)."""
        self._served[announce.version] = (announce, data)
        self._latest = announce
        self._announcer.put(announce.SerializeToString())

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                query = self._queries.get(timeout=0.1)
            except queue.Empty:
                continue
            try:
                self._answer(query)
            except Exception:  # a bad query must not end the serving thread
                log.exception("checkpoint query failed")
            finally:
                query.drop()

    def _answer(self, query: zenoh.Query) -> None:
        if str(query.key_expr) == keys.model_latest(self.namespace):
            if self._latest is not None:
                query.reply(query.key_expr, self._latest.SerializeToString())
            return
        request = ChunkRequest()
        try:
            request.ParseFromString(query.payload.to_bytes() if query.payload is not None else b"")
        except Exception:
            query.reply(query.key_expr, _chunk_error(request, ErrorCode.ERROR_CODE_UNDECODABLE, "not a ChunkRequest"))
            return
        served = self._served.get(request.version)
        if served is None or request.file not in served[1]:
            what = f"{request.version}/{request.file}"
            query.reply(query.key_expr, _chunk_error(request, ErrorCode.ERROR_CODE_NOT_FOUND, f"{what} is not served"))
            return
        announce, data = served
        blob = data[request.file]
        size = announce.chunk_size or self.chunk_size
        count = max(1, -(-len(blob) // size))
        if request.index >= count:
            message = f"chunk {request.index} of {request.file}: it has {count}"
            query.reply(query.key_expr, _chunk_error(request, ErrorCode.ERROR_CODE_NOT_FOUND, message))
            return
        piece = blob[request.index * size : (request.index + 1) * size]
        chunk = Chunk(version=request.version, file=request.file, index=request.index, count=count, data=piece)
        query.reply(query.key_expr, chunk.SerializeToString())

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        for entity in (self._latest_q, self._chunk_q, self._announcer):
            entity.undeclare()


def _chunk_error(request: ChunkRequest, code: int, message: str) -> bytes:
    reply = Chunk(version=request.version, file=request.file, index=request.index)
    reply.error.CopyFrom(Error(code=code, message=message))
    return reply.SerializeToString()


def latest(session: zenoh.Session, namespace: str, timeout: float = 1.0) -> CheckpointAnnounce | None:
    """The latest announced checkpoint, if a publisher is reachable."""
    for reply in session.get(keys.model_latest(namespace), timeout=timeout):
        if reply.ok is not None:
            announce = CheckpointAnnounce()
            try:
                announce.ParseFromString(reply.ok.payload.to_bytes())
            except Exception:
                continue
            return announce
    return None


def check_announce(announce: CheckpointAnnounce, max_bytes: int = MAX_CHECKPOINT_BYTES) -> None:
    """FetchError unless the announcement lists exactly a checkpoint's files, of a sane size."""
    names = sorted(f.name for f in announce.files)
    if names != sorted(FILES):
        raise FetchError(f"announced files {names}; a checkpoint is exactly {sorted(FILES)}")
    total = sum(f.size for f in announce.files)
    if total > max_bytes:
        raise FetchError(f"announced checkpoint is {total} bytes, over the limit of {max_bytes}")
    if not announce.version.startswith("vlc-") or announce.chunk_size == 0:
        raise FetchError(f"malformed announcement: version {announce.version!r}, chunk size {announce.chunk_size}")


def fetch(
    session: zenoh.Session,
    namespace: str,
    announce: CheckpointAnnounce,
    into: str | os.PathLike[str],
    timeout: float = 5.0,
    max_bytes: int = MAX_CHECKPOINT_BYTES,
) -> pathlib.Path:
    """Fetch the announced checkpoint into the directory `into`; FetchError when anything is off."""
    check_announce(announce, max_bytes)
    into = pathlib.Path(into)
    into.mkdir(parents=True, exist_ok=True)
    for entry in announce.files:
        blob = _fetch_file(session, namespace, announce, entry, timeout)
        digest = hashlib.sha256(blob).hexdigest()
        if len(blob) != entry.size or digest != entry.sha256:
            raise FetchError(
                f"{entry.name} of {announce.version} arrived as {len(blob)} bytes, sha256 {digest[:12]}; "
                f"announced {entry.size} bytes, sha256 {entry.sha256[:12]}"
            )
        (into / entry.name).write_bytes(blob)
    version = checkpoint.version_of(into / checkpoint.WEIGHTS_FILE)
    if version != announce.version:
        raise FetchError(f"weights give version {version}, announced {announce.version}")
    return into


def _fetch_file(session, namespace, announce, entry, timeout) -> bytes:
    parts: list[bytes] = []
    index, count = 0, None
    while count is None or index < count:
        request = ChunkRequest(version=announce.version, file=entry.name, index=index)
        chunk = None
        for reply in session.get(keys.model_chunk(namespace), payload=request.SerializeToString(), timeout=timeout):
            if reply.ok is None:
                continue
            candidate = Chunk()
            try:
                candidate.ParseFromString(reply.ok.payload.to_bytes())
            except Exception:
                continue
            if candidate.version == announce.version and candidate.file == entry.name and candidate.index == index:
                chunk = candidate
                break
        if chunk is None:
            raise FetchError(f"no reply for chunk {index} of {entry.name} of {announce.version} within {timeout:g} s")
        if chunk.HasField("error"):
            raise FetchError(f"chunk {index} of {entry.name}: {chunk.error.message}")
        count = chunk.count
        parts.append(chunk.data)
        if sum(map(len, parts)) > entry.size:
            raise FetchError(f"{entry.name} of {announce.version} is larger than the announced {entry.size} bytes")
        index += 1
    return b"".join(parts)
