"""Numbers to Rerun on one timeline: the `--rerun save:PATH.rrd | connect:URL` of the trainer's
commands (vlc-train per step, vlc-loop and vlc-harden per round).

One class for all three, so a figure logged by any of them reads the same in the viewer. The
trainer logs into the process-global recording under its command's application id; the
service's and actors' shared recording (client's rerun_target.py) is not needed here, since a
trainer's curves are read on their own.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from vlc_client.rerun_target import RerunTarget


def check_target(target: str | None) -> RerunTarget | None:
    """The parsed --rerun (None: off), or a clear error for one that is not save:PATH or connect:URL
    (the trainer's curves are read afterwards or in a running viewer; it serves none itself)."""
    if target is None:
        return None
    try:
        parsed = RerunTarget.parse(target)
    except ValueError:
        parsed = None
    if parsed is None or parsed.kind not in ("save", "connect"):
        raise ValueError(f"--rerun must be save:PATH or connect:URL, got {target!r}")
    return parsed


class RerunScalars:
    def __init__(self, target: str, application: str, timeline: str) -> None:
        import rerun as rr

        parsed = check_target(target)
        self.rr, self.timeline = rr, timeline
        rr.init(application)
        rr.save(parsed.where) if parsed.kind == "save" else rr.connect_grpc(parsed.where)

    def log(self, t: int, values: dict[str, Any], entity: Callable[[str], str]) -> None:
        """Each number of `values` (None, flags, text and nested entries skipped) at time `t`,
        under the entity path `entity(name)`."""
        self.rr.set_time(self.timeline, sequence=t)
        for name, value in values.items():
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                self.rr.log(entity(name), self.rr.Scalars(value))

    def close(self) -> None:
        self.rr.disconnect()  # flushes a saved recording
