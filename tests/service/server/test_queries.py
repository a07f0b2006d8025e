"""server/queries.py without a bus: score replies equal offline scoring, bad requests name their problem."""

import json

import numpy as np
import pytest

from vlc_client import codec
from vlc_client.proto import ErrorCode, ScoreRequest
from vlc_client.render_spec import RenderSpec
from vlc_service.server import queries
from vlc_service.server.stats import ServerStats
from vlc_service.streaming import StreamingScorer


def request(frames, caption="open the drawer") -> bytes:
    return ScoreRequest(caption=caption, frames=[codec.encode_rgb8(f) for f in frames]).SerializeToString()


def test_a_score_reply_is_the_offline_score_and_its_rewards_start_at_zero(kit):
    model, video = kit.tiny_model(), kit.frames(5)
    reply = queries.score(request(video), model, max_frames=10)
    assert not reply.HasField("error") and reply.model_version == model.version
    np.testing.assert_allclose(reply.scores, model.score_video(video, "open the drawer"), rtol=1e-6)
    np.testing.assert_allclose(reply.rewards, np.asarray(reply.scores) - reply.scores[0], atol=1e-6)


@pytest.mark.parametrize(
    "payload, code, says",
    [
        (b"\xff\xff", ErrorCode.ERROR_CODE_UNDECODABLE, "not a ScoreRequest"),
        (ScoreRequest(caption="x").SerializeToString(), ErrorCode.ERROR_CODE_BAD_REQUEST, "0 frames"),
        ("no caption", ErrorCode.ERROR_CODE_MISSING_CAPTION, "no caption"),
        ("11 frames", ErrorCode.ERROR_CODE_BAD_REQUEST, "11 frames; a score request takes 1-10"),
        (bytes(10 * (3 * 32 * 32 + 256) + 4097), ErrorCode.ERROR_CODE_PAYLOAD_TOO_LARGE, "score request of"),
        ("wrong size", ErrorCode.ERROR_CODE_BAD_IMAGE, "frame 0 is 16x16"),
    ],
)
def test_a_bad_score_request_gets_an_error_that_names_the_problem(kit, payload, code, says):
    payload = {
        "no caption": request(kit.frames(2), caption=""),
        "11 frames": request(kit.frames(11)),
        "wrong size": request(kit.frames(1, size=16)),
    }.get(payload, payload)
    reply = queries.score(payload, kit.tiny_model(), max_frames=10)
    assert reply.error.code == code and says in reply.error.message and not reply.scores


def test_the_status_reports_the_model_its_render_spec_and_the_counters(kit):
    model = kit.tiny_model()
    model.config = model.config.replace(render=RenderSpec.from_dict({"width": 32, "height": 32, "camera": "corner"}))
    stats = ServerStats()
    stats.received(3)
    stats.answered(1500, ok=True)
    stats.answered(0, ok=False)
    status = queries.status(queries.Serving("s-1", "cpu", 1 << 20), StreamingScorer(model), stats, queue_depth=2)
    assert (status.server_id, status.model_version, status.device) == ("s-1", model.version, "cpu")
    assert (status.observations, status.rewards, status.errors, status.queue_depth) == (3, 1, 1, 2)
    assert status.max_payload_bytes == 1 << 20
    assert RenderSpec.served_in(status) == RenderSpec(camera="corner", width=32, height=32)
    assert (
        json.loads(status.render_json) == RenderSpec(camera="corner", width=32, height=32).to_dict()
    )  # the deprecated copy


def test_the_status_serves_the_render_spec_that_owns_the_frame_size(kit):
    status = queries.status(queries.Serving("s-1", "cpu", 1 << 20), StreamingScorer(kit.tiny_model()), ServerStats(), 0)
    assert RenderSpec.served_in(status) == RenderSpec.from_dict(kit.TINY_RENDER)
    assert json.loads(status.render_json) == RenderSpec.from_dict(kit.TINY_RENDER).to_dict()
