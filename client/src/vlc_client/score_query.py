"""A whole video scored by a running vlc-server, through its `score` queryable.

    reply = score_video(session, "default", frames, "open the drawer")  # frames (T, H, W, 3) uint8
    reply.scores[t], reply.rewards[t]  # S(window_t, caption), and score_t - score_0

The server takes frames of its model's size (its Status says which: `render`); `vlc-score`
fits a video to it first.
"""

from __future__ import annotations

import numpy as np
import zenoh

from vlc_client import codec, keys
from vlc_client.proto import ErrorCode, ScoreReply, ScoreRequest
from vlc_client.reward_client import CriticError, NoServerError


def score_video(
    session: zenoh.Session, namespace: str, frames: np.ndarray, caption: str, timeout: float = 60.0
) -> ScoreReply:
    """The server's per-step scores of `frames` (T, H, W, 3) for `caption`; CriticError if it refuses."""
    request = ScoreRequest(caption=caption, frames=[codec.encode_rgb8(frame) for frame in frames])
    for reply in session.get(keys.score(namespace), payload=request.SerializeToString(), timeout=timeout):
        if reply.ok is None:
            continue
        answer = ScoreReply.FromString(reply.ok.payload.to_bytes())
        if answer.error.code != ErrorCode.ERROR_CODE_UNSPECIFIED:
            raise CriticError(answer.error)
        return answer
    raise NoServerError(f"no vlc-server answered on {keys.score(namespace)} within {timeout:g} s")
