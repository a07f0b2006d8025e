"""Reward curves to Rerun: one series per episode, at an entity path that mirrors the bus key.

    vlc/<ns>/reward/<actor_id>/<episode_id>     reward on the `step` timeline
    vlc/<ns>/score/<actor_id>/<episode_id>      the raw critic score

`--rerun` takes one of: off, serve (a gRPC server plus a browser viewer on this host; the URL
is printed), save:PATH.rrd, connect:URL (stream to a running viewer, e.g.
rerun+http://127.0.0.1:9876/proxy); see vlc_client.rerun_sink.
"""

from __future__ import annotations

import logging

from vlc_client.rerun_sink import RerunTarget, open_recording

log = logging.getLogger("vlc.rerun")


class RewardLog:
    """Logs rewards to a Rerun recording of its own (never the process-global one)."""

    def __init__(
        self, target: RerunTarget, application: str = "vlc-server", namespace: str = "default", web_port=None
    ) -> None:
        import rerun as rr

        self.rr = rr
        self.recording, self.url = open_recording(target, application, namespace, web_port)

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
