"""Reward curves to Rerun: one series per episode, at an entity path that mirrors the bus key.

    vlc/<ns>/reward/<actor_id>/<episode_id>     reward on the `step` timeline
    vlc/<ns>/score/<actor_id>/<episode_id>      the raw critic score

`--rerun` takes one of: off, serve (a gRPC server plus a browser viewer on this host; the URL
is printed), save:PATH.rrd, connect:URL (stream to a running viewer, e.g.
rerun+http://127.0.0.1:9876/proxy). A .rrd opens only in a viewer of the same rerun-sdk version.
"""

from __future__ import annotations

import dataclasses
import logging

log = logging.getLogger("vlc.rerun")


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


class RewardLog:
    """Logs rewards to a Rerun recording of its own (never the process-global one)."""

    def __init__(self, target: RerunTarget, application: str = "vlc-server", web_port: int | None = None):
        import rerun as rr

        self.rr = rr
        self.recording = rr.RecordingStream(application)
        self.url = ""
        if target.kind == "save":
            self.recording.save(target.where)
            self.url = target.where
        elif target.kind == "connect":
            self.recording.connect_grpc(target.where)
            self.url = target.where
        elif target.kind == "serve":
            grpc_url = self.recording.serve_grpc()
            rr.serve_web_viewer(web_port=web_port, open_browser=False, connect_to=grpc_url)
            port = web_port or 9090
            self.url = f"http://127.0.0.1:{port}/?url={grpc_url}"
        else:
            raise ValueError("RewardLog needs a target other than off")

    def reward(self, namespace: str, actor_id: str, episode_id: str, step: int, reward: float, score: float) -> None:
        rec = self.recording
        rec.set_time("step", sequence=step)
        rec.log(f"vlc/{namespace}/reward/{actor_id}/{episode_id}", self.rr.Scalars(reward))
        rec.log(f"vlc/{namespace}/score/{actor_id}/{episode_id}", self.rr.Scalars(score))

    def event(self, path: str, text: str) -> None:
        self.recording.log(path, self.rr.TextLog(text), static=False)

    def close(self) -> None:
        try:
            self.recording.flush(timeout_sec=5.0)
            self.recording.disconnect()
        except Exception as err:  # the viewer may be gone; closing must not fail the server's exit
            log.warning("closing the Rerun recording: %s", err)
