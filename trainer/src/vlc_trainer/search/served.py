"""A vlc-server of one checkpoint and a rollout pool that scores through it, for a search.

    with ServedSearch(checkpoint, SearchOptions(frame_every=2, workers=2)) as served:
        served.pool.run(jobs); served.render, served.version   # what the server said it serves

The server is a child process on a free loopback port with its own namespace, as every bench
starts its servers; the render spec comes from its Status, so the rollouts are rendered as
its model was trained.
"""

from __future__ import annotations

import pathlib
import subprocess

from vlc_client.bus import BusConfig, free_loopback_endpoint, open_session
from vlc_client.render_spec import RenderSpec
from vlc_client.server_process import query_status, start_server, wait_for_server_at
from vlc_client.signals import stop_processes
from vlc_service.server.cli import private_server_flags
from vlc_trainer.search.options import SearchOptions
from vlc_trainer.search.rollouts import RolloutPool, RolloutSettings

NAMESPACE = "search"


def served_render(endpoint: str, namespace: str) -> tuple[RenderSpec, str]:
    """The render spec and model version the server at `endpoint` reports."""
    session = open_session(BusConfig(connect=(endpoint,)))
    try:
        status = query_status(session, namespace)
    finally:
        session.close()
    if status is None or RenderSpec.served_in(status) is None:
        raise RuntimeError("the server sent no render spec: it is older than the optimizer")
    return RenderSpec.served_in(status), status.model_version


class ServedSearch:
    def __init__(self, checkpoint: pathlib.Path, options: SearchOptions) -> None:
        self.endpoint = free_loopback_endpoint()
        self.server = start_server(
            private_server_flags(checkpoint, self.endpoint, NAMESPACE, threads=options.server_threads),
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        )  # fmt: skip
        self.pool = None
        try:
            wait_for_server_at(self.endpoint, NAMESPACE, self.server, timeout=180)
            self.render, self.version = served_render(self.endpoint, NAMESPACE)
            self.pool = RolloutPool(RolloutSettings(self.endpoint, NAMESPACE, self.render, options.space, options.frame_every),
                                    options.workers)  # fmt: skip
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        if self.pool is not None:
            self.pool.close()
            self.pool = None
        stop_processes([self.server])

    def __enter__(self) -> ServedSearch:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
