"""A vlc-server child process: start it, know when it is up, ask its status.

The one harness behind every place that runs a server of its own (the benchmarks, `make
demo`, the tests) or asks one what it serves (the actors' render spec, vlc-record). It lives
in the client core although it starts the service: it runs the `vlc-server` executable
installed beside this interpreter (or, with the packages on PYTHONPATH uninstalled, the module
vlc_service.server.cli) and learns everything else over the bus, as any actor would, so it
imports no service code (client <- service <- trainer) and no torch.

    server = start_server(["--listen", endpoint, "--namespace", "lab"], stderr=subprocess.PIPE)
    wait_for_server(session, "lab", server)          # ServerNotUp, with its stderr, if it dies first
    wait_for_server_at(endpoint, "lab", server)      # the same, for a caller that holds no session
    status = query_status(session, "lab")            # a Status, or None when nobody answers
"""

from __future__ import annotations

import importlib.util
import pathlib
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from typing import IO, Any

import zenoh

from vlc_client import keys
from vlc_client.bus import BusConfig, open_session
from vlc_client.proto import Status

SERVER_EXECUTABLE = "vlc-server"
# How much of a dead server's stderr an error quotes: its last lines hold the traceback.
STDERR_TAIL_LINES = 30

Redirect = int | IO[Any] | None
"""What subprocess.Popen takes for stdout/stderr: None (inherit), subprocess.PIPE/DEVNULL, a file."""


class ServerNotUp(RuntimeError):
    """The vlc-server never came up: its process exited first, or the wait ran out."""


def server_executable() -> pathlib.Path:
    """The vlc-server entry point of this environment: beside sys.executable, so the same venv
    (or image) that runs the caller serves it."""
    return pathlib.Path(sys.executable).with_name(SERVER_EXECUTABLE)


def server_command(python: str = sys.executable) -> list[str]:
    """How to run vlc-server from `python`: its console script beside the interpreter, or, where
    the packages are on PYTHONPATH without being installed (a GPU machine's image, say), the
    module `vlc_service.server.cli` run by the interpreter itself."""
    script = pathlib.Path(python).with_name(SERVER_EXECUTABLE)
    if script.exists():
        return [str(script)]
    if importlib.util.find_spec("vlc_service") is not None:  # a name lookup: the client imports no service code
        return [python, "-m", "vlc_service.server.cli"]
    raise FileNotFoundError(f"no {SERVER_EXECUTABLE} beside {python} and no vlc_service to import: install vlc-service")


def start_server(
    argv_extra: Sequence[str],
    *,
    stdout: Redirect = None,
    stderr: Redirect = None,
    env: Mapping[str, str] | None = None,
) -> subprocess.Popen:
    """Start `vlc-server *argv_extra` and return at once (it is not up yet: `wait_for_server`).

    stdout/stderr as subprocess.Popen's (default: this process's own); pipes are text. Give
    stderr=subprocess.PIPE for `wait_for_server` to quote a failed start, but only to a server
    that logs little (--log-level warning): an unread pipe that fills up stalls it.
    """
    argv = [*server_command(), *argv_extra]
    return subprocess.Popen(argv, stdout=stdout, stderr=stderr, env=None if env is None else dict(env), text=True)


def wait_for_server(
    session: zenoh.Session,
    namespace: str,
    server_proc: subprocess.Popen | None = None,
    *,
    server_id: str | None = None,
    timeout: float = 120.0,
    poll_s: float = 0.05,
) -> None:
    """Return once a server's liveliness token is visible on `session` (`server_id`'s, or any
    server's of `namespace`).

    The token is what actors wait for, and a server declares it after its queryables, so by
    then its status answers too. Raises ServerNotUp when `server_proc` exits first (quoting
    its stderr when that is a pipe) or when `timeout` s go by.
    """
    key = keys.alive_servers(namespace) if server_id is None else keys.alive_server(namespace, server_id)
    deadline = time.monotonic() + timeout
    while True:
        if server_proc is not None and server_proc.poll() is not None:
            raise ServerNotUp(
                f"vlc-server exited with status {server_proc.returncode} before it came up{_stderr_tail(server_proc)}"
            )
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise ServerNotUp(f"no vlc-server came up within {timeout:g} s: no liveliness token on {key}")
        if any(reply.ok is not None for reply in session.liveliness().get(key, timeout=min(0.5, remaining))):
            return
        time.sleep(poll_s)


def wait_for_server_at(endpoint: str, namespace: str, server_proc: subprocess.Popen | None = None, **wait: Any) -> None:
    """`wait_for_server` over a session of its own, connected to `endpoint` and closed after: for a
    parent that holds no session (its actors open their own). `wait`: server_id, timeout, poll_s."""
    session = open_session(BusConfig(connect=(endpoint,)))
    try:
        wait_for_server(session, namespace, server_proc, **wait)
    finally:
        session.close()


def query_status(session: zenoh.Session, namespace: str, timeout: float = 5.0) -> Status | None:
    """The Status of one server of `namespace` (the first to answer), or None if none does in
    `timeout` s: model version, render spec, counts, latencies."""
    for reply in session.get(keys.status(namespace), timeout=timeout):
        if reply.ok is not None:
            return Status.FromString(reply.ok.payload.to_bytes())
    return None


def _stderr_tail(process: subprocess.Popen) -> str:
    """The last lines the exited process wrote to its stderr pipe, to end a message; '' when not piped."""
    if process.stderr is None:
        return ""
    text = process.stderr.read()  # it has exited: this reads to the end and returns
    if isinstance(text, bytes):  # a Popen of someone else's, without text=True
        text = text.decode(errors="replace")
    lines = text.strip().splitlines()[-STDERR_TAIL_LINES:]
    return ":\n" + "\n".join(lines) if lines else " (its stderr is empty)"
