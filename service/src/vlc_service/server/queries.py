"""The server's two queryables as plain functions: a score request and a status, from what they read.

Neither touches Zenoh: the server's query threads hand them the query's bytes and what the
answer is made of, and publish what they return, so each is tested without a bus.
"""

from __future__ import annotations

import dataclasses
import json
import time

import numpy as np

from vlc_client import codec
from vlc_client.proto import Error, ErrorCode, ScoreReply, ScoreRequest, Status
from vlc_service.server.stats import ServerStats
from vlc_service.streaming import LoadedModel, StreamingScorer


@dataclasses.dataclass(frozen=True)
class Serving:
    """Who is answering: what a status reports beside the counters."""

    server_id: str
    device: str
    max_payload_bytes: int


def status(serving: Serving, scorer: StreamingScorer, stats: ServerStats, queue_depth: int) -> Status:
    """The server's status: its model, live state and the counters of `stats`."""
    model = scorer.model
    render = model.config.render
    return Status(
        server_id=serving.server_id,
        model_version=model.version,
        device=serving.device,
        live_episodes=scorer.live_episodes,
        queue_depth=queue_depth,
        observations=stats.observations,
        rewards=stats.rewards,
        errors=stats.errors,
        latency_p50_ms=stats.latency_ms(50),
        latency_p99_ms=stats.latency_ms(99),
        uptime_s=stats.uptime_s,
        mean_batch_size=stats.mean_batch(),
        state_bytes=scorer.feature_bytes(),
        dropped=stats.dropped,
        max_payload_bytes=serving.max_payload_bytes,
        render=render.to_proto(),
        render_json=json.dumps(render.to_dict(), sort_keys=True),  # deprecated copy
    )


def health(scorer: StreamingScorer, stats: ServerStats, queue_depth: int) -> dict[str, float]:
    """The few numbers the live view plots beside the rewards (a status, rounded for display)."""
    return {
        "mean_batch_size": round(stats.mean_batch(), 2),
        "queue_depth": queue_depth,
        "latency_p50_ms": round(stats.latency_ms(50), 2),
        "latency_p99_ms": round(stats.latency_ms(99), 2),
        "live_episodes": scorer.live_episodes,
        "observations": stats.observations,
        "errors": stats.errors,
    }


def score(payload: bytes, model: LoadedModel, max_frames: int) -> ScoreReply:
    """Per-step scores and rewards of a whole video (a ScoreRequest), or the Error that says why not."""
    t0 = time.perf_counter_ns()
    reply = ScoreReply(model_version=model.version)
    try:
        frames, caption = _score_input(payload, model.frame_size, max_frames)
        scores = model.score_video(frames, caption)  # (T,)
        if not np.isfinite(scores).all():
            raise _BadRequest(ErrorCode.ERROR_CODE_NON_FINITE, "the critic gave a non-finite score")
        reply.scores.extend(scores.tolist())
        reply.rewards.extend((scores - scores[0]).tolist())
    except _BadRequest as bad:
        reply.error.CopyFrom(Error(code=bad.code, message=bad.message))
    reply.server_us = min((time.perf_counter_ns() - t0) // 1000, 2**32 - 1)
    return reply


class _BadRequest(Exception):
    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code, self.message = code, message


def _score_input(payload: bytes, size: int, max_frames: int) -> tuple[np.ndarray, str]:
    """The frames (T, size, size, 3) and caption of a ScoreRequest, checked before any is decoded."""
    limit = max_frames * (3 * size * size + 256) + 4096  # the largest valid request, and a margin
    if len(payload) > limit:
        why = f"score request of {len(payload)} bytes; {max_frames} frames of {size}x{size} take {limit}"
        raise _BadRequest(ErrorCode.ERROR_CODE_PAYLOAD_TOO_LARGE, why)
    request = ScoreRequest()
    try:
        request.ParseFromString(payload)
    except Exception:
        raise _BadRequest(ErrorCode.ERROR_CODE_UNDECODABLE, "the query payload is not a ScoreRequest") from None
    if not request.caption:
        raise _BadRequest(ErrorCode.ERROR_CODE_MISSING_CAPTION, "the score request has no caption")
    if not 1 <= len(request.frames) <= max_frames:
        why = f"{len(request.frames)} frames; a score request takes 1-{max_frames}"
        raise _BadRequest(ErrorCode.ERROR_CODE_BAD_REQUEST, why)
    frames = []
    for t, image in enumerate(request.frames):
        try:
            frame = codec.decode_rgb8(image)  # (H, W, 3)
        except ValueError as err:
            raise _BadRequest(ErrorCode.ERROR_CODE_BAD_IMAGE, f"frame {t}: {err}") from None
        if frame.shape != (size, size, 3):
            why = f"frame {t} is {frame.shape[0]}x{frame.shape[1]}; the model takes {size}x{size}"
            raise _BadRequest(ErrorCode.ERROR_CODE_BAD_IMAGE, why)
        frames.append(frame)
    return np.stack(frames), request.caption  # (T, size, size, 3)
