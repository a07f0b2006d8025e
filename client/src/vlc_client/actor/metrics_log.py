"""vlc-actor's episode and evaluation metrics: OUT/metrics.jsonl and, when asked, Rerun."""

from __future__ import annotations

import json
import pathlib

from vlc_client.rerun_target import RerunTarget, open_recording


class MetricsLog:
    """Episode and evaluation metrics to OUT/metrics.jsonl and, when asked, to Rerun."""

    def __init__(self, path: pathlib.Path, rerun: str, namespace: str, actor_id: str) -> None:
        self.file = path.open("a", buffering=1)  # line-buffered: follow it with tail -f
        self.rerun, self.prefix = None, f"vlc/{namespace}/actor/{actor_id}"
        target = RerunTarget.parse(rerun)
        if target.kind != "off":
            import rerun as rr

            self.rr = rr
            self._opened = open_recording(target, namespace)
            self.rerun = self._opened.stream
            print(f"vlc-actor: metrics to Rerun: {self._opened.where}", flush=True)

    def write(self, record: dict) -> None:
        self.file.write(json.dumps(record) + "\n")
        if self.rerun is None:
            return
        self.rerun.set_time("env_step", sequence=record["step"])
        self.rerun.set_time("step", sequence=record["step"])  # so the server's view shows it on its timeline
        for name in ("return", "success", "eval_success_rate"):
            if name in record:
                self.rerun.log(f"{self.prefix}/{name}", self.rr.Scalars(float(record[name])))

    def close(self) -> None:
        self.file.close()
        if self.rerun is not None:
            self._opened.close()
