"""Where a process sends its Rerun data: `--rerun off | serve | save:PATH.rrd | connect:URL`.

`serve` starts the `rerun` viewer of this environment as a child process, hosting a gRPC
server (port 9876) and the browser viewer (port 9090) on loopback only (`serve:WEB_PORT:GRPC_PORT`
picks other ports). The SDK's own in-process server (rerun-sdk 0.41 `serve_grpc` and
`serve_web_viewer`) listens on every interface and takes no bind address, and the view
shows every caption and camera frame, so binding beyond loopback is an explicit choice
(`bind`, the commands' `--rerun-bind 0.0.0.0`).

Every VLC process of one namespace logs into one recording: application id `vlc-critic`,
recording id `vlc-<namespace>` (Rerun tells recordings apart by both), so the server's reward
curves and the actors' metrics land in one recording, under the server's blueprint, when they
connect to the same viewer (`connect:URL`), and `.rrd` files saved by several processes open together
(`rerun server.rrd actor.rrd`). Needs rerun-sdk (the service has it; the client's `actor`
extra brings it); an .rrd opens only in a viewer of the same rerun-sdk version.
"""

from __future__ import annotations

import dataclasses
import pathlib
import socket
import subprocess
import tempfile
import time
from typing import Any

LOOPBACK = "127.0.0.1"


@dataclasses.dataclass(frozen=True)
class RerunTarget:
    kind: str  # "off" | "serve" | "save" | "connect"
    where: str = ""
    bind: str = LOOPBACK
    """The address a `serve` viewer listens on; 0.0.0.0 or :: is every interface."""

    @classmethod
    def parse(cls, spec: str) -> RerunTarget:
        if spec in ("off", "", "none"):
            return cls("off")
        if spec == "serve":
            return cls("serve")
        if spec.startswith("serve:"):
            ports = spec.split(":")[1:]
            if len(ports) != 2 or not all(p.isdigit() and 0 < int(p) < 65536 for p in ports):
                raise ValueError(f"--rerun serve:WEB_PORT:GRPC_PORT needs two ports, got {spec!r}")
            return cls("serve", ":".join(ports))
        for kind in ("save", "connect"):
            if spec.startswith(kind + ":") and len(spec) > len(kind) + 1:
                return cls(kind, spec[len(kind) + 1 :])
        raise ValueError(
            f"--rerun must be off, serve, serve:WEB_PORT:GRPC_PORT, save:PATH or connect:URL, got {spec!r}"
        )

    def ports(self) -> tuple[int, int]:
        """(web viewer, gRPC) ports of a serve target."""
        if not self.where:
            return 9090, 9876
        web, grpc = self.where.split(":")
        return int(web), int(grpc)


APPLICATION_ID = "vlc-critic"


def recording_id(namespace: str) -> str:
    return f"vlc-{namespace}"


@dataclasses.dataclass
class Recording:
    """An open recording: its stream, where it goes, and the viewer process `serve` started."""

    stream: Any  # rerun.RecordingStream
    where: str
    viewer: subprocess.Popen | None = None

    def close(self) -> None:
        """Flush and disconnect; a served viewer is stopped with it."""
        try:
            self.stream.flush(timeout_sec=5.0)
            self.stream.disconnect()
        finally:
            if self.viewer is not None:
                self.viewer.terminate()
                try:
                    self.viewer.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    self.viewer.kill()


def open_recording(target: RerunTarget, namespace: str, web_port: int | None = None) -> Recording:
    """A recording of its own (never the process-global one), opened on `target`."""
    import rerun as rr

    if target.kind == "off":
        raise ValueError("open_recording needs a target other than off")
    stream = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id(namespace))
    if target.kind == "save":
        stream.save(target.where)
        return Recording(stream, target.where)
    if target.kind == "connect":
        stream.connect_grpc(target.where)
        return Recording(stream, target.where)
    web, grpc = target.ports()
    web = web_port or web
    viewer = start_viewer(target.bind, web, grpc)
    host = LOOPBACK if target.bind in (LOOPBACK, "localhost") else socket.gethostname()
    grpc_url = f"rerun+http://{LOOPBACK}:{grpc}/proxy"
    try:
        stream.connect_grpc(grpc_url)
    except Exception:
        viewer.kill()
        raise
    return Recording(stream, f"http://{host}:{web}/?url=rerun+http://{host}:{grpc}/proxy", viewer)


def start_viewer(bind: str, web: int, grpc: int, timeout: float = 30.0) -> subprocess.Popen:
    """The `rerun` viewer of this environment serving the web viewer and gRPC on `bind`, once both listen."""
    exe = viewer_executable()
    argv = [str(exe), "--serve-web", "--bind", bind, "--port", str(grpc), "--web-viewer-port", str(web),
            "--server-memory-limit", "1GiB", "--hide-welcome-screen"]  # fmt: skip
    taken = [port for port in (web, grpc) if _listening(port)]
    if taken:
        raise ValueError(
            f"--rerun serve: port(s) {', '.join(map(str, taken))} already in use; pick others with serve:WEB:GRPC"
        )
    log = tempfile.TemporaryFile("w+")  # a file, not a pipe: a chatty viewer never blocks on it
    viewer = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=log, text=True)
    deadline = time.monotonic() + timeout
    while not (_listening(grpc) and _listening(web)):
        if viewer.poll() is not None:
            log.seek(0)
            raise ValueError(f"the rerun viewer exited ({viewer.returncode}): {log.read()[-1000:].strip()}")
        if time.monotonic() > deadline:
            viewer.kill()
            raise ValueError(f"the rerun viewer did not listen on ports {web} and {grpc} within {timeout:g} s")
        time.sleep(0.05)
    return viewer


def viewer_executable() -> pathlib.Path:
    """The viewer binary itself: the `rerun` script beside sys.executable only starts it as a child,
    which a stop of the script would leave running."""
    try:
        import rerun_cli
    except ImportError:
        raise ValueError("--rerun serve needs the rerun viewer (rerun-sdk's rerun_cli)") from None
    exe = pathlib.Path(rerun_cli.__file__).with_name("rerun")
    if not exe.exists():
        raise ValueError(f"--rerun serve needs the rerun viewer; {exe} is missing")
    return exe


def _listening(port: int) -> bool:
    try:
        socket.create_connection((LOOPBACK, port), timeout=0.2).close()
        return True
    except OSError:
        return False
