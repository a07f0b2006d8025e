"""`vlc-train --publish`: hand each newly selected checkpoint to running servers over the bus.

Every time validation selects a new OUT/best, its two files are read into memory, announced
on vlc/<ns>/model/announce and served in chunks (vlc_service.checkpoint_bus); servers that
follow models fetch, verify and hot-swap it. After the last step the publisher can stay up
(--publish-hold-s) so that a server started later still fetches the latest model.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import socket
import time

from vlc_client.bus import DEFAULT_ENDPOINT, BusConfig, open_session
from vlc_client.keys import DEFAULT_NAMESPACE


@dataclasses.dataclass(frozen=True)
class Publishing:
    """Where and how `vlc-train --publish` announces its checkpoints."""

    publish: bool = False
    """Announce each newly selected checkpoint on the bus and serve its bytes, for vlc-server to hot-swap."""
    namespace: str = DEFAULT_NAMESPACE
    """Bus namespace of the servers to hand models to (vlc/<ns>/model/...)."""
    publish_hold_s: float = 0.0
    """After training, keep serving the last model this long for late-joining servers (-1: until Ctrl-C)."""
    bus: BusConfig = BusConfig()
    """Where to join the bus (no --listen, --connect or --zenoh-config: connect to tcp/127.0.0.1:7447)."""


class TrainingPublisher:
    """A Zenoh session and a CheckpointPublisher for one training run."""

    def __init__(self, config: Publishing) -> None:
        self.config = config
        self.session = open_session(config.bus.or_default(connect=(DEFAULT_ENDPOINT,)))
        source = f"vlc-train@{socket.gethostname()}:{os.getpid()}"
        from vlc_service.checkpoint_bus import CheckpointPublisher  # torch: loaded when publishing starts

        self.publisher = CheckpointPublisher(self.session, config.namespace, source=source)
        self.published: list[str] = []

    def publish(self, directory: pathlib.Path) -> str:
        announce = self.publisher.publish(directory)
        self.published.append(announce.version)
        return announce.version

    def hold(self) -> None:
        """Serve the latest model for --publish-hold-s (Ctrl-C ends a -1 hold cleanly)."""
        seconds = self.config.publish_hold_s
        if not self.published or seconds == 0:
            return
        print(f"vlc-train: serving {self.published[-1]} on the bus "
              f"{'until Ctrl-C' if seconds < 0 else f'for {seconds:g} s'}", flush=True)  # fmt: skip
        deadline = time.monotonic() + seconds if seconds > 0 else float("inf")
        try:
            while time.monotonic() < deadline:
                time.sleep(min(0.5, max(0.0, deadline - time.monotonic())))
        except KeyboardInterrupt:
            pass

    def close(self) -> None:
        self.publisher.close()
        self.session.close()
