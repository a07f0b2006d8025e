"""A camera that renders on a thread of its own, so that rendering overlaps the learner's work.

An off-policy actor's step is: env step, render, send the frame, and a SAC update. The
update does not need this step's frame (its batch comes from the replay buffer), and both
MuJoCo's renderer and torch release the GIL, so the frame can be rendered on a second core
while the update runs on the first (BENCHMARKS.md, "Where an RL step's time goes"):

    camera = CameraThread(lambda: metaworld_camera(env, spec))   # the GL context is made there
    job = camera.submit(lambda frame: client.submit(episode, t, frame, caption))
    agent.update(batch)        # meanwhile
    camera.finish()            # before the simulator moves again: the frame has been read

An EGL context is current on one thread at a time, so the camera is made, used and closed on
its thread only. The caller must not step the simulator while a frame is being rendered
from it: `finish()` waits for that (VLCRewardEnv calls it before every step and reset).
"""

from __future__ import annotations

import concurrent.futures
import time
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")
Camera = Callable[[], np.ndarray]


class CameraThread:
    """A camera made by `make_camera` and called on one worker thread; jobs run in submit order."""

    def __init__(self, make_camera: Callable[[], Camera]) -> None:
        self._pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="vlc-camera")
        self._camera = self._pool.submit(make_camera).result()  # its failure is raised here, in the caller
        self._last: concurrent.futures.Future | None = None
        self.render_s, self.frames = 0.0, 0  # seconds spent rendering on the thread, and frames rendered

    def _frame(self) -> np.ndarray:
        started = time.perf_counter()
        frame = self._camera()
        self.render_s += time.perf_counter() - started
        self.frames += 1
        return frame

    def submit(self, then: Callable[[np.ndarray], T]) -> concurrent.futures.Future[T]:
        """Render a frame on the thread and hand it to `then` there; the future holds what `then` returns."""
        job = self._pool.submit(lambda: then(self._frame()))
        self._last = job
        return job

    def __call__(self) -> np.ndarray:
        """A frame now (waits for it): the plain camera's interface."""
        return self.submit(lambda frame: frame).result()

    def finish(self) -> None:
        """Wait until every frame submitted so far has been rendered (and handed on): the
        simulator may move again. A job's error stays in its future, for whoever reads it."""
        if self._last is not None:
            concurrent.futures.wait([self._last])

    def close(self) -> None:
        closer: Any = getattr(self._camera, "close", None)
        try:
            if closer is not None:
                self._pool.submit(closer).result()
        finally:
            self._pool.shutdown(wait=True)

    def __enter__(self) -> CameraThread:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def flatten(job: concurrent.futures.Future) -> concurrent.futures.Future:
    """A future of a future as one future: it settles when the inner one does (or the outer fails)."""
    out: concurrent.futures.Future = concurrent.futures.Future()

    def copy(inner: concurrent.futures.Future) -> None:
        if inner.cancelled():
            out.cancel()
            return
        error = inner.exception()
        out.set_exception(error) if error is not None else out.set_result(inner.result())

    def on_job(outer: concurrent.futures.Future) -> None:
        error = outer.exception()
        if error is not None:
            out.set_exception(error)
        else:
            outer.result().add_done_callback(copy)

    job.add_done_callback(on_job)
    return out
