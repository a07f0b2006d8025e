"""CameraThread: the camera lives on one thread of its own; jobs run there in order; errors reach the caller."""

import concurrent.futures
import threading

import numpy as np
import pytest

from vlc_client.camera_thread import CameraThread, flatten


class RecordingCamera:
    """Counts its frames and notes the thread of every call (an EGL context is current on one thread)."""

    def __init__(self) -> None:
        self.threads = {threading.get_ident()}
        self.count = 0

    def __call__(self) -> np.ndarray:
        self.threads.add(threading.get_ident())
        self.count += 1
        return np.full((4, 4, 3), self.count, np.uint8)

    def close(self) -> None:
        self.threads.add(threading.get_ident())


def test_the_camera_is_made_used_and_closed_on_one_thread_that_is_not_the_callers():
    made = []
    camera = CameraThread(lambda: made.append(RecordingCamera()) or made[0])
    assert camera()[0, 0, 0] == 1
    jobs = [camera.submit(lambda frame: int(frame[0, 0, 0])) for _ in range(5)]
    assert [job.result() for job in jobs] == [2, 3, 4, 5, 6]  # in submit order
    camera.close()
    assert len(made[0].threads) == 1 and threading.get_ident() not in made[0].threads
    assert camera.frames == 6 and camera.render_s > 0


def test_a_camera_that_cannot_be_made_fails_in_the_constructor():
    def broken():
        raise RuntimeError("no EGL display")

    with pytest.raises(RuntimeError, match="no EGL display"):
        CameraThread(broken)


def test_finish_waits_for_the_frame_being_rendered():
    release = threading.Event()

    def slow_camera():
        release.wait(10)
        return np.zeros((2, 2, 3), np.uint8)

    with CameraThread(lambda: slow_camera) as camera:
        job = camera.submit(lambda frame: frame.shape)
        assert not job.done()  # submit returned while the frame is still being rendered
        waiter = threading.Thread(target=camera.finish)
        waiter.start()
        waiter.join(0.2)
        assert waiter.is_alive()  # finish() holds the caller until the camera is done with the simulator
        release.set()
        waiter.join(10)
        assert not waiter.is_alive() and job.result() == (2, 2, 3)


def test_flatten_settles_with_the_inner_future_or_either_ones_error():
    outer, inner = concurrent.futures.Future(), concurrent.futures.Future()
    flat = flatten(outer)
    outer.set_result(inner)
    assert not flat.done()
    inner.set_result("reward")
    assert flat.result(1) == "reward"

    failed = concurrent.futures.Future()
    flat = flatten(failed)
    failed.set_exception(ValueError("payload too large"))
    with pytest.raises(ValueError, match="payload too large"):
        flat.result(1)

    outer, inner = concurrent.futures.Future(), concurrent.futures.Future()
    flat = flatten(outer)
    outer.set_result(inner)
    inner.set_exception(TimeoutError("no answer"))
    with pytest.raises(TimeoutError, match="no answer"):
        flat.result(1)
