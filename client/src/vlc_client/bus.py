"""Opening a Zenoh session the way every VLC process does: loopback unless told otherwise.

Zenoh's own defaults listen on every interface (`tcp/[::]:0`) and scout by multicast; a
reward service should not appear on a lab network by accident, so a `BusConfig` left at its
defaults binds to 127.0.0.1 and turns multicast scouting off. Peers then find each other
through the endpoints they connect to (and Zenoh's gossip among connected peers).

    server:  BusConfig(listen=("tcp/127.0.0.1:7447",))     # the default of vlc-server
    actor:   BusConfig(connect=("tcp/127.0.0.1:7447",))    # the default of the actors
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import socket
import threading
from typing import Literal

import zenoh

from vlc_client.keys import DEFAULT_ENDPOINT  # noqa: F401  (re-exported: the bus's default, read here by its users)

# What a session listens on when nothing is given: loopback, a port of the OS's choosing.
LOOPBACK_ANY_PORT = "tcp/127.0.0.1:0"


@dataclasses.dataclass(frozen=True)
class BusConfig:
    """Where this process joins the Zenoh bus."""

    mode: Literal["peer", "client", "router"] = "peer"
    """Zenoh mode: "peer" (no router needed), "client" (through a router), "router"."""
    listen: tuple[str, ...] = ()
    """Endpoints to listen on, e.g. tcp/127.0.0.1:7447 (none given: loopback, any free port; clients listen nowhere)."""
    connect: tuple[str, ...] = ()
    """Endpoints to connect to, e.g. tcp/127.0.0.1:7447 (a server, another peer or a router)."""
    zenoh_config: pathlib.Path | None = None
    """A Zenoh JSON5 config file, applied first; --mode/--listen/--connect given here override it."""
    multicast: bool = False
    """Multicast scouting (off: nothing is discovered beyond the endpoints given)."""

    def or_default(self, listen: tuple[str, ...] = (), connect: tuple[str, ...] = ()) -> BusConfig:
        """This config, or the given endpoints when it names none (no --listen, --connect or --zenoh-config).

        How each command gets its well-known endpoint without letting a default override a
        config file: the server listens on DEFAULT_ENDPOINT, actors and the trainer connect to it.
        """
        if self.listen or self.connect or self.zenoh_config is not None:
            return self
        return dataclasses.replace(self, listen=listen, connect=connect)

    def to_zenoh(self) -> zenoh.Config:
        if self.zenoh_config is not None:
            if not self.zenoh_config.is_file():
                raise ValueError(f"Zenoh config file {self.zenoh_config} does not exist")
            try:
                config = zenoh.Config.from_file(str(self.zenoh_config))
            except Exception as err:  # zenoh raises its own ZError on a bad file
                raise ValueError(f"bad Zenoh config file {self.zenoh_config}: {err}") from None
        else:
            config = zenoh.Config()
        if self.zenoh_config is None or self.mode != "peer":
            config.insert_json5("mode", json.dumps(self.mode))
        listen = self.listen
        if not listen and self.zenoh_config is None and self.mode != "client":
            listen = (LOOPBACK_ANY_PORT,)
        if listen:
            config.insert_json5("listen/endpoints", json.dumps(list(listen)))
        if self.connect:
            config.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        if self.zenoh_config is None or self.multicast:
            config.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast))
        return config


def free_loopback_endpoint() -> str:
    """A tcp endpoint on 127.0.0.1 with a port free right now (for tests, benchmarks, the demo)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


_opened_in_pid: int | None = None  # the process that opened a session through here, if any


def open_session(bus: BusConfig) -> zenoh.Session:
    """A Zenoh session for `bus`; ValueError naming the endpoint when it cannot be opened, and
    RuntimeError in a process forked from one that had opened a session (Zenoh would hang)."""
    global _opened_in_pid
    if _opened_in_pid is not None and _opened_in_pid != os.getpid():
        raise RuntimeError(
            f"this process was forked from process {_opened_in_pid} after it opened a Zenoh session, and "
            "Zenoh hangs in such a child: start processes with spawn (multiprocessing.get_context('spawn'); "
            "for gymnasium.make_vec(..., vectorization_mode='async') pass vector_kwargs={'context': 'spawn'})"
        )
    config = bus.to_zenoh()
    try:
        session = zenoh.open(config)
    except Exception as err:  # e.g. the port is taken, or an endpoint does not parse
        where = ", ".join(bus.listen + bus.connect) or "the default endpoints"
        raise ValueError(f"cannot open a Zenoh {bus.mode} session on {where}: {err}") from None
    _opened_in_pid = os.getpid()
    _close_at_exit(session)
    return session


# Zenoh runs each Python callback (a subscriber's, a queryable's) on a non-daemon thread of its
# own that ends only when its session closes, and the interpreter waits for non-daemon threads
# before it runs `atexit`: a program that forgets `close()` (an env, a RewardClient, a session)
# would never exit. Sessions opened here are closed when the program's own threads are done.
_open_sessions: list[zenoh.Session] = []
_sessions_lock = threading.Lock()
_ZENOH_THREAD = "pyo3-closure"  # the name zenoh's callback threads carry (their target's)


_exit_hook = False


def _forget_parents_sessions() -> None:
    """In a forked child: the parent's sessions are not this process's to close (Zenoh would hang)."""
    global _sessions_lock
    _open_sessions.clear()
    _sessions_lock = threading.Lock()  # another thread may have held it at the fork


os.register_at_fork(after_in_child=_forget_parents_sessions)


def _close_at_exit(session: zenoh.Session) -> None:
    global _exit_hook
    with _sessions_lock:
        if not _exit_hook:
            try:  # threading's own exit hooks run before it joins the non-daemon threads; atexit's after
                threading._register_atexit(_close_open_sessions)
                _exit_hook = True
            except RuntimeError:  # a session opened while the interpreter shuts down: nothing left to wait for
                pass
        _open_sessions[:] = [s for s in _open_sessions if not s.is_closed()]  # those closed since: forgotten
        _open_sessions.append(session)


def _close_open_sessions() -> None:
    """At interpreter exit: wait for the program's own non-daemon threads (they may still use a
    session, and the interpreter would wait for them anyway), then close what is still open."""
    main = threading.main_thread()
    for thread in threading.enumerate():
        if thread is not main and not thread.daemon and _ZENOH_THREAD not in thread.name:
            thread.join()
    with _sessions_lock:
        sessions, _open_sessions[:] = list(_open_sessions), []
    for session in sessions:
        try:
            if not session.is_closed():
                session.close()
        except Exception:  # noqa: BLE001 - at exit, nothing is left to tell
            pass
