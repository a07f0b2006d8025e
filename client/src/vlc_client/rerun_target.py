"""Where a process sends its Rerun data: `--rerun off | serve | save:PATH.rrd | connect:URL`.

`serve` hosts a gRPC server (port 9876) and the browser viewer (port 9090) in this process;
`serve:WEB_PORT:GRPC_PORT` picks other ports.

Every VLC process of one namespace logs into one recording: application id `vlc-critic`,
recording id `vlc-<namespace>` (Rerun tells recordings apart by both), so the server's reward
curves and the actors' metrics land in one recording, under the server's blueprint, when they
connect to the same viewer (`connect:URL`), and `.rrd` files saved by several processes open together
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


def open_recording(target: RerunTarget, namespace: str, web_port: int | None = None):
    """(RecordingStream, where it goes): a recording of its own, never the process-global one."""
    import rerun as rr

    if target.kind == "off":
        raise ValueError("open_recording needs a target other than off")
    recording = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id(namespace))
    if target.kind == "save":
        recording.save(target.where)
        return recording, target.where
    if target.kind == "connect":
        recording.connect_grpc(target.where)
        return recording, target.where
    web, grpc = target.ports()
    web = web_port or web
    grpc_url = recording.serve_grpc(grpc_port=grpc)
    rr.serve_web_viewer(web_port=web, open_browser=False, connect_to=grpc_url)
    return recording, f"http://127.0.0.1:{web}/?url={grpc_url}"
