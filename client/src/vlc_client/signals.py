"""Stopping a process that saves its work on KeyboardInterrupt, whoever stops it.

Supervisors (`kill`, `make demo`, `vlc-bench rl`, Docker, systemd) stop a process with SIGTERM,
whose default action ends Python at once: `finally` blocks never run, so an actor would lose
its policy and a parent would leave its children behind. Ctrl-C often arrives together with a
supervisor's SIGTERM (the terminal signals the whole process group, the parent then stops its
children), and a second KeyboardInterrupt raised inside the first one's clean-up would cut the
saving short. So the first of either signal stops the process, and later ones are ignored.
A parent stops its children with `stop_processes`: SIGTERM, time to save, then SIGKILL.
"""

from __future__ import annotations

import signal
import subprocess
import time
from collections.abc import Iterable


def stop_once_on_sigterm_or_ctrl_c() -> None:
    """The first SIGTERM or SIGINT raises KeyboardInterrupt in the main thread; later ones are ignored.

    Call it from the main thread. A SIGINT that is already ignored stays ignored (a background
    job of a non-interactive shell is started that way on purpose); SIGKILL still ends a stuck run.
    """
    handled = [signal.SIGTERM]
    if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:
        handled.append(signal.SIGINT)

    def stop(signum: int, frame: object) -> None:
        for sig in handled:
            signal.signal(sig, signal.SIG_IGN)
        raise KeyboardInterrupt

    for sig in handled:
        signal.signal(sig, stop)


def stop_processes(processes: Iterable[subprocess.Popen], timeout: float = 30.0) -> None:
    """SIGTERM to each process still running, then wait for all (they save on the way out);
    whatever still runs `timeout` seconds later is killed."""
    processes = list(processes)
    for process in processes:
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + timeout
    for process in processes:
        try:
            process.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
