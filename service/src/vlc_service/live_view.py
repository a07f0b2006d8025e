"""The live view of a running critic in Rerun: reward curves, cameras, server health.

Entities (one recording, `vlc-<ns>`, shared with actors that log to it):

    vlc/<ns>/reward/<actor>/<episode>     reward on the `step` timeline (the bus key, per episode)
    vlc/<ns>/camera/<actor>               the actor's latest frame, every --rerun-view.frame-every steps
    vlc/<ns>/server/<id>/health           a table of the server's health, refreshed every second
    vlc/<ns>/server/<id>/events           model loads and rejections (text events)
    vlc/<ns>/server/<id>/<measure>        the same health figures as scalars, on the `server_s` timeline
    vlc/<ns>/actor/<actor>/...            what vlc-actor logs (success rate on `step` = env steps)

The blueprint sent with the recording gives one time-series view per actor in which its
episodes overlay (x: step within the episode): the latest episode wide and yellow, finished
ones thin and green when they succeeded (the success flag actors send), red when they did
not, grey when unknown; beside them each actor's camera (titled with its caption), the health
table, the events and the actors' success rate. It is re-sent when an actor or a caption
appears (at most `max_actors` actors get views).

Bounded cost: a reward point every `reward_every` steps (2: half the logging, the same curve
to the eye), gathered for `flush_s` and sent as one column per episode (a few calls a second
instead of one per point: the viewer lags by that much, the server's interpreter is spared);
Zenoh's and the scorer's threads only enqueue (a bounded queue: what does not
fit is dropped and counted, never waited for); one thread of its own does the logging. A
camera frame every `frame_every` steps, shrunk to at most 64 px; per actor only the last
`keep_episodes` episodes stay visible (older ones are hidden: a click on the legend shows
them). What the viewer holds is bounded by its own memory limit (`rerun --memory-limit`;
the `serve` gRPC server keeps at most 1 GiB), which drops the oldest data first.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import queue
import threading
import time

import numpy as np

from vlc_client.keys import DEFAULT_NAMESPACE
from vlc_client.rerun_target import RerunTarget, open_recording

log = logging.getLogger("vlc.rerun")

LATEST = (255, 200, 0)  # the episode being played
SUCCEEDED = (40, 180, 70)
FAILED = (220, 50, 50)
UNKNOWN = (150, 150, 150)


@dataclasses.dataclass(frozen=True)
class RerunLimits:
    """What the live view may cost."""

    reward_every: int = 2
    """Log a reward point every this many steps (and every episode's first and last): the curve's resolution."""
    frame_every: int = 10
    """Log an actor's camera frame every this many steps (0: never)."""
    keep_episodes: int = 10
    """Episodes per actor kept visible; older ones are hidden (still in the legend)."""
    max_actors: int = 8
    """Actors that get views in the blueprint (all are logged)."""
    max_queue: int = 8192
    """Batches of steps waiting to be logged; beyond it they are dropped (counted), the server never waits."""
    flush_s: float = 0.5
    """Reward points are gathered this long, then sent as one column per episode (fewer, larger log calls)."""

    def __post_init__(self) -> None:
        if (
            self.reward_every < 1
            or self.frame_every < 0
            or self.keep_episodes < 1
            or self.max_actors < 1
            or self.max_queue < 1
            or not 0 <= self.flush_s <= 10
        ):
            raise ValueError(f"Rerun limits must be positive, got {self}")


@dataclasses.dataclass
class Step:
    """One scored observation, as the log needs it."""

    actor_id: str
    episode_id: str
    step: int
    caption: str
    reward: float
    last: bool
    success: bool | None
    frame: np.ndarray | None  # (H, W, 3) uint8, only on the steps that log a frame


@dataclasses.dataclass
class ActorView:
    caption: str = ""
    episodes: collections.deque = dataclasses.field(default_factory=collections.deque)  # ids, oldest first
    succeeded: dict[str, bool | None] = dataclasses.field(default_factory=dict)


class RewardLog:
    """Logs to a Rerun recording of its own (never the process-global one), on its own thread."""

    def __init__(
        self,
        target: RerunTarget,
        namespace: str = DEFAULT_NAMESPACE,
        web_port: int | None = None,
        server_id: str = "server",
        limits: RerunLimits | None = None,
    ) -> None:
        import rerun as rr
        import rerun.blueprint as rrb

        self.rr, self.rrb = rr, rrb
        self.namespace, self.server_id = namespace, server_id
        self.limits = limits or RerunLimits()
        self._opened = open_recording(target, namespace, web_port)
        self.recording, self.url = self._opened.stream, self._opened.where
        self.dropped = 0
        self._actors: dict[str, ActorView] = {}
        self._queue: queue.Queue = queue.Queue(maxsize=self.limits.max_queue)
        self._started = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="vlc-rerun", daemon=True)
        self._thread.start()
        self._send_blueprint()

    # -- called by the server: never blocks -------------------------------------------------

    def wants_step(self, step: int, last: bool) -> bool:
        return every_nth(step, last, self.limits.reward_every)

    def wants_frame(self, step: int, last: bool) -> bool:
        return bool(self.limits.frame_every) and every_nth(step, last, self.limits.frame_every)

    def steps(self, steps: list[Step]) -> None:
        self._offer(("steps", steps))

    def health(self, figures: dict[str, float], model_version: str) -> None:
        self._offer(("health", (figures, model_version)))

    def event(self, text: str) -> None:
        self._offer(("event", text))

    def _offer(self, item) -> None:
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self.dropped += len(item[1]) if item[0] == "steps" else 1

    # -- the logging thread -----------------------------------------------------------------

    def _run(self) -> None:
        pending: list[Step] = []  # steps gathered for the next flush
        deadline = None  # when they must be sent
        while True:
            timeout = None if deadline is None else max(0.0, deadline - time.monotonic())
            try:
                kind, payload = self._queue.get(timeout=timeout)
            except queue.Empty:
                kind, payload = "flush", None
            try:
                if kind == "steps":
                    pending.extend(payload)
                    deadline = deadline or time.monotonic() + self.limits.flush_s
                if pending and (kind != "steps" or time.monotonic() >= deadline):
                    steps, pending, deadline = pending, [], None
                    self._log_steps(steps)
                if kind == "health":
                    self._log_health(*payload)
                elif kind == "event":
                    self._log_event(payload)
            except Exception:  # the view must never take the server down
                log.exception("logging to Rerun failed")
            if kind == "stop":
                return

    def _log_steps(self, steps: list[Step]) -> None:
        """Bookkeeping and frames step by step; the reward points as one column per episode."""
        rr, rec, ns = self.rr, self.recording, self.namespace
        points: dict[str, tuple[list[int], list[float]]] = {}
        for s in steps:
            view = self._actors.get(s.actor_id)
            if view is None or view.caption != s.caption:
                view = self._actors.setdefault(s.actor_id, ActorView())
                view.caption = s.caption
                self._send_blueprint()
            if s.episode_id not in view.succeeded:
                self._new_episode(view, s.actor_id, s.episode_id)
            if s.success:
                view.succeeded[s.episode_id] = True
            elif s.success is False and view.succeeded[s.episode_id] is None:
                view.succeeded[s.episode_id] = False
            index, values = points.setdefault(f"vlc/{ns}/reward/{s.actor_id}/{s.episode_id}", ([], []))
            index.append(s.step)
            values.append(s.reward)
            if s.frame is not None:
                rec.set_time("step", sequence=s.step)
                rec.log(f"vlc/{ns}/camera/{s.actor_id}", rr.Image(shrink(s.frame)))
            if s.last:
                self._style(s.actor_id, s.episode_id, view.succeeded[s.episode_id], latest=False)
        for path, (index, values) in points.items():
            rec.send_columns(path, indexes=[rr.TimeColumn("step", sequence=index)],
                             columns=rr.Scalars.columns(scalars=values))  # fmt: skip

    def _new_episode(self, view: ActorView, actor_id: str, episode_id: str) -> None:
        if view.episodes:  # the previous latest is finished, whether or not its last step came
            previous = view.episodes[-1]
            self._style(actor_id, previous, view.succeeded.get(previous), latest=False)
        view.episodes.append(episode_id)
        view.succeeded[episode_id] = None
        self._style(actor_id, episode_id, None, latest=True)
        while len(view.episodes) > self.limits.keep_episodes:
            # Hidden, not cleared: a Clear does not remove points from a time-series plot (a
            # range query); the series stays in the legend, where a click shows it again.
            old = view.episodes.popleft()
            self._style(actor_id, old, view.succeeded.pop(old, None), latest=False, visible=False)

    def _style(self, actor_id: str, episode_id: str, succeeded: bool | None, latest: bool, visible=True) -> None:
        if latest:
            color, width, name = LATEST, 3.0, f"{episode_id} (latest)"
        else:
            color = {True: SUCCEEDED, False: FAILED, None: UNKNOWN}[succeeded]
            outcome = {True: "success", False: "failure", None: "outcome unknown"}[succeeded]
            width, name = 1.5, f"{episode_id} ({outcome})"
        path = f"vlc/{self.namespace}/reward/{actor_id}/{episode_id}"
        lines = self.rr.SeriesLines(colors=[color], widths=[width], names=[name], visible_series=[visible])
        self.recording.log(path, lines, static=True)

    def _log_health(self, figures: dict[str, float], model_version: str) -> None:
        rr, rec = self.rr, self.recording
        base = f"vlc/{self.namespace}/server/{self.server_id}"
        rows = "\n".join(f"| {name.replace('_', ' ')} | {value:g} |" for name, value in figures.items())
        table = f"| model | {model_version} |\n|---|---|\n{rows}\n| rerun steps dropped | {self.dropped} |"
        rec.log(f"{base}/health", rr.TextDocument(table, media_type=rr.MediaType.MARKDOWN), static=True)
        rec.set_time("server_s", duration=time.monotonic() - self._started)
        for name, value in figures.items():
            rec.log(f"{base}/{name}", rr.Scalars(value))

    def _log_event(self, text: str) -> None:
        stamp = time.strftime("%H:%M:%S")
        self.recording.set_time("server_s", duration=time.monotonic() - self._started)
        self.recording.log(f"vlc/{self.namespace}/server/{self.server_id}/events", self.rr.TextLog(f"{stamp} {text}"))

    def _send_blueprint(self) -> None:
        self.recording.send_blueprint(self.blueprint())

    def blueprint(self):
        """One reward view per actor (episodes overlaid), cameras, health, events, success rate."""
        rrb, ns = self.rrb, self.namespace
        actors = list(self._actors.items())[: self.limits.max_actors]
        rewards = [
            rrb.TimeSeriesView(origin=f"vlc/{ns}/reward/{a}", name=f"{a}: reward per step, one line per episode")
            for a, _ in actors
        ] or [rrb.TimeSeriesView(origin=f"vlc/{ns}/reward", name="rewards (no actor yet)")]
        cameras = [rrb.Spatial2DView(origin=f"vlc/{ns}/camera/{a}", name=f"{a}: {v.caption}") for a, v in actors]
        side = [
            *([rrb.Grid(*cameras)] if cameras else []),
            rrb.TextDocumentView(origin=f"vlc/{ns}/server/{self.server_id}/health", name="server health"),
            rrb.TextLogView(origin=f"vlc/{ns}/server", name="server events (model versions)"),
            rrb.TimeSeriesView(
                origin=f"vlc/{ns}/actor",
                contents="$origin/*/eval_success_rate",
                name="actors: eval success rate over env steps",
            ),  # fmt: skip
        ]
        layout = rrb.Horizontal(rrb.Vertical(*rewards), rrb.Vertical(*side), column_shares=[3, 2])
        return rrb.Blueprint(layout, rrb.TimePanel(timeline="step"), collapse_panels=True)

    def close(self) -> None:
        self._queue.put(("stop", None))
        self._thread.join(timeout=10)
        try:
            self._opened.close()
        except Exception as err:  # the viewer may be gone; closing must not fail the server's exit
            log.warning("closing the Rerun recording: %s", err)


def every_nth(step: int, last: bool, every: int) -> bool:
    """Decimation that keeps an episode's first (step 0) and last steps."""
    return step % every == 0 or last


def shrink(frame: np.ndarray, most: int = 64) -> np.ndarray:
    """(H, W, 3) -> at most `most` px on a side, by striding (cheap; a preview, not data)."""
    k = max(1, -(-max(frame.shape[:2]) // most))
    return np.ascontiguousarray(frame[::k, ::k])  # (H / k, W / k, 3)
