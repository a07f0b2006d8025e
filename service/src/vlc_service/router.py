"""vlc-router: a Zenoh router for running the system as several processes without Docker.

Servers and actors then join as Zenoh clients (`--mode client --connect ENDPOINT`), and
several vlc-server replicas can share the actors (`vlc-server --shard I/N`). Loopback and no
multicast scouting by default, like every VLC process; `--zenoh-config` takes a full Zenoh
router config (e.g. docker/zenoh/router.json5, with access control).

    vlc-router                                       # tcp/127.0.0.1:7447
    vlc-server --mode client --connect tcp/127.0.0.1:7447 --shard 0/2
    vlc-server --mode client --connect tcp/127.0.0.1:7447 --shard 1/2
    vlc-actor --task reach-v3 --mode client --connect tcp/127.0.0.1:7447
"""

from __future__ import annotations

import dataclasses
import pathlib
import signal
import threading

from vlc_client.bus import DEFAULT_ENDPOINT, BusConfig, open_session
from vlc_service import entrypoint


@dataclasses.dataclass(frozen=True)
class Args:
    listen: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    """Endpoints to listen on (a routable address, e.g. tcp/0.0.0.0:7447, exposes the bus to the network)."""
    connect: tuple[str, ...] = ()
    """Other routers to connect to (one router per host)."""
    zenoh_config: pathlib.Path | None = None
    """A Zenoh JSON5 router config, applied first; --listen/--connect given here override it."""
    multicast: bool = False
    """Multicast scouting (off: only the endpoints given)."""
    duration_s: float = 0.0
    """Stop after this many seconds (0: run until Ctrl-C or SIGTERM)."""

    def __post_init__(self) -> None:
        if self.duration_s < 0:
            raise ValueError(f"--duration-s must be >= 0, got {self.duration_s}")

    def bus(self) -> BusConfig:
        listen = () if self.zenoh_config is not None and self.listen == (DEFAULT_ENDPOINT,) else self.listen
        return BusConfig(mode="router", listen=listen, connect=self.connect, zenoh_config=self.zenoh_config,
                         multicast=self.multicast)  # fmt: skip


def main(args: Args) -> None:
    bus = args.bus()
    session = open_session(bus)
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        where = ", ".join(bus.listen) or f"the endpoints of {bus.zenoh_config}"
        print(f"vlc-router: routing on {where} (zid {session.info.zid()}); Ctrl-C stops", flush=True)
        stop.wait(args.duration_s or None)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        session.close()
    print("vlc-router: stopped", flush=True)


def cli() -> None:
    entrypoint.run("vlc-router", Args, main, __doc__)


if __name__ == "__main__":
    cli()
