"""Where a process sends its Rerun data: `--rerun off | serve | save:PATH.rrd | connect:URL`.

Every VLC process of one namespace logs into the recording id `vlc-<namespace>`, so the
server's reward curves and the actors' metrics land in one recording when they connect to the
same viewer (`connect:URL`), and `.rrd` files saved by several processes open together
(`rerun server.rrd actor.rrd`). Needs rerun-sdk (the service has it; the client's `actor`
extra brings it); an .rrd opens only in a viewer of the same rerun-sdk version.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class RerunTarget:
    kind: str  # "off" | "serve" | "save" | "connect"
    where: str = ""

    @classmethod
    def parse(cls, spec: str) -> RerunTarget:
        if spec in ("off", "", "none"):
            return cls("off")
        if spec == "serve":
            return cls("serve")
        for kind in ("save", "connect"):
            if spec.startswith(kind + ":") and len(spec) > len(kind) + 1:
                return cls(kind, spec[len(kind) + 1 :])
        raise ValueError(f"--rerun must be off, serve, save:PATH or connect:URL, got {spec!r}")


def recording_id(namespace: str) -> str:
    return f"vlc-{namespace}"


def open_recording(target: RerunTarget, application: str, namespace: str, web_port: int | None = None):
    """(RecordingStream, where it goes): a recording of its own, never the process-global one."""
    import rerun as rr

    if target.kind == "off":
        raise ValueError("open_recording needs a target other than off")
    recording = rr.RecordingStream(application, recording_id=recording_id(namespace))
    if target.kind == "save":
        recording.save(target.where)
        return recording, target.where
    if target.kind == "connect":
        recording.connect_grpc(target.where)
        return recording, target.where
    grpc_url = recording.serve_grpc()
    rr.serve_web_viewer(web_port=web_port, open_browser=False, connect_to=grpc_url)
    return recording, f"http://127.0.0.1:{web_port or 9090}/?url={grpc_url}"
