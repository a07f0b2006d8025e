"""Stopping a process that saves its work on KeyboardInterrupt, whoever stops it.

Supervisors (`kill`, `make demo`, `vlc-bench rl`, Docker, systemd) stop a process with SIGTERM,
whose default action ends Python at once: `finally` blocks never run, so an actor would lose
its policy and a parent would leave its children behind. Ctrl-C often arrives together with a
supervisor's SIGTERM (the terminal signals the whole process group, the parent then stops its
children), and a second KeyboardInterrupt raised inside the first one's clean-up would cut the
saving short. So the first of either signal stops the process, and later ones are ignored.
"""

from __future__ import annotations

import signal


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
