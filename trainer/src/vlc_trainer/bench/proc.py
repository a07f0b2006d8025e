"""What a live process has cost, read from Linux's /proc: the benches' one way of asking."""

from __future__ import annotations

import pathlib


def cpu_seconds(pid: int) -> float | None:
    """CPU time of a process's live threads (Rerun's and Zenoh's included), to the nanosecond;
    None once the process is gone.

    Per-thread schedstat rather than /proc/PID/stat, whose 10 ms ticks read 0 over a short run.
    A thread that already ended is not counted: read it from processes whose threads live as
    long as they do (servers, trainers), before they stop.
    """
    try:
        tasks = list(pathlib.Path(f"/proc/{pid}/task").iterdir())
    except (FileNotFoundError, ProcessLookupError):
        return None
    total = 0
    for task in tasks:
        try:
            total += int((task / "schedstat").read_text().split()[0])  # ns on the CPU
        except (FileNotFoundError, ProcessLookupError):  # the thread ended meanwhile
            pass
    return total / 1e9


def rss_bytes(pid: int) -> int:
    """Resident memory of a live process."""
    for line in pathlib.Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise RuntimeError(f"no VmRSS for pid {pid}")
