"""The two critics `vlc-score` can ask: a checkpoint loaded in this process, or a running server.

Both give the same numbers for the same frames: the server's `score` queryable runs the same
`LoadedModel.score_video` (tested in tests/trainer/score/test_cli.py).
"""

from __future__ import annotations

import pathlib

import numpy as np

from vlc_client.render_spec import RenderSpec


class LocalCritic:
    """A checkpoint in this process (no server needed)."""

    def __init__(self, directory: pathlib.Path, device: str = "cpu") -> None:
        from vlc_service import checkpoint
        from vlc_service.streaming import LoadedModel

        model, config = checkpoint.load(directory, device=device)
        self.model = LoadedModel(model, config.version, config)
        self.version = self.model.version
        self.spec = config.render
        self.where = str(directory)

    def score(self, frames: np.ndarray, caption: str) -> np.ndarray:
        return self.model.score_video(frames, caption)  # (T,)

    def close(self) -> None:
        pass


class ServedCritic:
    """The `score` queryable of the vlc-server behind `endpoint`."""

    def __init__(self, endpoint: str, namespace: str, timeout: float) -> None:
        from vlc_client.bus import BusConfig, open_session
        from vlc_client.reward_client import NoServerError
        from vlc_client.server_process import query_status

        self.session = open_session(BusConfig(connect=(endpoint,)))
        self.namespace, self.timeout = namespace, timeout
        status = query_status(self.session, namespace, timeout=min(timeout, 10.0))
        if status is None:
            self.session.close()
            raise NoServerError(f"no vlc-server answered on {endpoint}, namespace {namespace!r}: start one "
                                "(`vlc-server`) or score in this process with --checkpoint")  # fmt: skip
        self.version = status.model_version
        self.spec = RenderSpec.served_in(status) or RenderSpec()
        self.where = f"{status.server_id} at {endpoint}"

    def score(self, frames: np.ndarray, caption: str) -> np.ndarray:
        from vlc_client.score_query import score_video

        reply = score_video(self.session, self.namespace, frames, caption, self.timeout)
        self.version = reply.model_version
        return np.asarray(reply.scores, dtype=np.float32)  # (T,)

    def close(self) -> None:
        self.session.close()
