"""vlc-server on real Zenoh sessions (loopback, multicast off) with a tiny random critic."""

import threading
import time

import numpy as np
import pytest
import torch

from vlc_client import codec, keys
from vlc_client.proto import Error, ErrorCode, Reward, ScoreReply, ScoreRequest, Status
from vlc_service.model import Critic
from vlc_service.model.critic import window
from vlc_service.server import Batching
from vlc_service.settings import WireLimits


def offline_scores(model, video, caption):
    """The reference: at every step, the 12-frame window through the whole model, nothing cached."""
    with torch.no_grad():
        clips = torch.from_numpy(np.stack([video[window(t, 12)] for t in range(len(video))]))  # (T, 12, H, W, 3)
        return model.model(clips, [caption] * len(video))[:, -1].numpy()  # (T,)


def test_rewards_for_several_concurrent_episodes_equal_offline_scoring(sessions, serve, kit):
    model = kit.tiny_model()
    serve(model)
    actors = [kit.Actor(sessions[1], f"actor-{i}") for i in range(3)]
    videos = {a.actor_id: kit.frames(25, seed=i) for i, a in enumerate(actors)}
    captions = {
        a.actor_id: c for a, c in zip(actors, ["open the drawer", "press the button", "reach the goal"], strict=False)
    }

    def run(actor):
        for t, frame in enumerate(videos[actor.actor_id]):
            actor.send("ep-0", t, frame, captions[actor.actor_id], last=t == 24)

    threads = [threading.Thread(target=run, args=(a,)) for a in actors]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    for actor in actors:
        answers = actor.answers(25)
        assert all(isinstance(m, Reward) for m in answers), [m for m in answers if isinstance(m, Error)]
        assert [m.step for m in answers] == list(range(25))  # in step order
        expected = offline_scores(model, videos[actor.actor_id], captions[actor.actor_id])
        np.testing.assert_allclose([m.score for m in answers], expected, atol=1e-5)
        np.testing.assert_allclose([m.reward for m in answers], expected - expected[0], atol=1e-5)
        assert {m.model_version for m in answers} == {model.version}
        assert all(m.server_us > 0 and m.actor_id == actor.actor_id for m in answers)
        assert actor.nothing_more()  # exactly one answer per observation


def bad_inputs(actor, good_frame, kit):
    """(what, payload, expected code): every kind of bad input the server must answer."""
    obs = actor.observation
    small = kit.frames(1, size=16)[0]
    wrong_encoding = obs("fresh-0", 0, good_frame)
    wrong_encoding.image.encoding = "bgr8"
    short = obs("fresh-1", 0, good_frame)
    short.image.data = short.image.data[:-7]
    spoofed = obs("fresh-2", 0, good_frame)
    spoofed.actor_id = "someone-else"
    no_image = obs("fresh-3", 0, good_frame)
    no_image.ClearField("image")
    huge = obs("fresh-4", 0, good_frame)
    huge.caption = "x" * 200_000
    poisoned = good_frame.copy()
    poisoned[0, 0] = (1, 2, 3)
    S = lambda m: m.SerializeToString()  # noqa: E731
    return [
        ("undecodable bytes", b"\xff\xfe not a protobuf", ErrorCode.ERROR_CODE_UNDECODABLE),
        ("wrong image size", S(obs("bad", 0, small)), ErrorCode.ERROR_CODE_BAD_IMAGE),
        ("wrong encoding", S(wrong_encoding), ErrorCode.ERROR_CODE_BAD_IMAGE),
        ("short image bytes", S(short), ErrorCode.ERROR_CODE_BAD_IMAGE),
        ("no image", S(no_image), ErrorCode.ERROR_CODE_BAD_IMAGE),
        ("missing caption", S(obs("bad", 0, good_frame, caption="")), ErrorCode.ERROR_CODE_MISSING_CAPTION),
        ("unknown episode", S(obs("never-started", 5, good_frame)), ErrorCode.ERROR_CODE_UNKNOWN_EPISODE),
        ("spoofed actor id", S(spoofed), ErrorCode.ERROR_CODE_BAD_REQUEST),
        ("oversized payload", S(huge), ErrorCode.ERROR_CODE_PAYLOAD_TOO_LARGE),
        ("episode start", S(obs("bad-ep", 0, good_frame)), None),
        ("step gap", S(obs("bad-ep", 2, good_frame)), ErrorCode.ERROR_CODE_STEP_GAP),
        ("repeated step", S(obs("bad-ep", 0, good_frame)), ErrorCode.ERROR_CODE_STEP_ORDER),
        ("caption change", S(obs("bad-ep", 1, good_frame, caption="close it")), ErrorCode.ERROR_CODE_CAPTION_CHANGED),
        ("nan-producing frame", S(obs("bad-ep", 1, poisoned)), ErrorCode.ERROR_CODE_NON_FINITE),
        ("the episode goes on", S(obs("bad-ep", 1, good_frame)), None),
    ]


class PoisonedCritic(Critic):
    """A real tiny critic whose image encoder returns NaN for frames whose first pixel is (1, 2, 3)."""

    def encode_frames(self, images):
        feats = super().encode_frames(images)  # (N, W)
        poisoned = (images[:, 0, 0] == torch.tensor([1, 2, 3], dtype=torch.uint8)).all(dim=1)  # (N,)
        return torch.where(poisoned[:, None], torch.full_like(feats, float("nan")), feats)


def test_every_bad_input_gets_its_error_while_a_good_stream_keeps_getting_rewards(sessions, serve, kit):
    model = kit.tiny_model(cls=PoisonedCritic)
    serve(model, wire=WireLimits(max_payload_bytes=64 * 1024))
    good, bad = kit.Actor(sessions[1], "good"), kit.Actor(sessions[1], "bad")
    video = kit.frames(len(bad_inputs(bad, kit.frames(1)[0], kit)) + 5, seed=3)
    cases = bad_inputs(bad, video[0], kit)
    for t, (_, payload, _) in enumerate(cases):
        good.send("g", t, video[t])
        bad.send_raw(payload)
    for t in range(len(cases), len(video)):
        good.send("g", t, video[t])
    rewards = good.answers(len(video))
    assert [type(m) for m in rewards] == [Reward] * len(video) and [m.step for m in rewards] == list(range(len(video)))
    np.testing.assert_allclose([m.score for m in rewards], offline_scores(model, video, kit.CAPTION), atol=1e-5)
    answers = bad.answers(len(cases))
    for (what, _, code), answer in zip(cases, answers, strict=False):
        if code is None:
            assert isinstance(answer, Reward), f"{what}: {answer}"
        else:
            assert isinstance(answer, Error) and answer.code == code, f"{what}: expected {code}, got {answer}"
            assert answer.message and answer.actor_id == "bad", what
    oversized = answers[[c[0] for c in cases].index("oversized payload")]
    assert oversized.episode_id == "fresh-4" and "limit is 65536" in oversized.message  # identity read from the prefix
    assert bad.nothing_more() and good.nothing_more()


def test_a_full_queue_answers_overloaded_and_keeps_one_answer_per_observation_in_order(sessions, serve, kit):
    class SlowCritic(Critic):
        def encode_frames(self, images):
            time.sleep(0.15)
            return super().encode_frames(images)

    serve(kit.tiny_model(cls=SlowCritic), batching=Batching(max_batch=1, max_queue=2))
    actor = kit.Actor(sessions[1])
    video = kit.frames(12)
    for t, frame in enumerate(video):
        actor.send("e", t, frame)
    answers = actor.answers(len(video), timeout=20)
    assert [m.step for m in answers] == list(range(len(video)))
    codes = [getattr(m, "code", None) for m in answers]
    assert ErrorCode.ERROR_CODE_OVERLOADED in codes and isinstance(answers[0], Reward)
    # After the first refused step, the episode expects that step again: later ones are gaps or overloads.
    first_refused = codes.index(ErrorCode.ERROR_CODE_OVERLOADED)
    assert all(isinstance(m, Error) for m in answers[first_refused:])


def test_score_and_status_queryables_and_the_liveliness_token(sessions, serve, kit):
    model = kit.tiny_model()
    serve(model, server_id="scorer-1", wire=WireLimits(max_score_frames=20))
    actor_side = sessions[1]
    video = kit.frames(17, seed=5)
    request = ScoreRequest(caption=kit.CAPTION, frames=[codec.encode_rgb8(f) for f in video])
    (reply,) = [r.ok for r in actor_side.get(keys.score(kit.NS), payload=request.SerializeToString(), timeout=10)]
    scores = ScoreReply.FromString(reply.payload.to_bytes())
    np.testing.assert_allclose(scores.scores, offline_scores(model, video, kit.CAPTION), atol=1e-5)
    assert scores.rewards[0] == 0 and scores.model_version == model.version and not scores.HasField("error")

    too_long = ScoreRequest(caption=kit.CAPTION, frames=list(request.frames) * 2)  # 34 frames
    (reply,) = [r.ok for r in actor_side.get(keys.score(kit.NS), payload=too_long.SerializeToString(), timeout=10)]
    error = ScoreReply.FromString(reply.payload.to_bytes()).error
    assert error.code == ErrorCode.ERROR_CODE_PAYLOAD_TOO_LARGE and "20 frames of 32x32" in error.message

    bad = ScoreRequest(caption="", frames=request.frames[:2])
    (reply,) = [r.ok for r in actor_side.get(keys.score(kit.NS), payload=bad.SerializeToString(), timeout=10)]
    assert ScoreReply.FromString(reply.payload.to_bytes()).error.code == ErrorCode.ERROR_CODE_MISSING_CAPTION

    actor = kit.Actor(actor_side)
    for t, frame in enumerate(video[:5]):
        actor.send("e", t, frame)
    actor.answers(5)
    (reply,) = [r.ok for r in actor_side.get(keys.status(kit.NS), timeout=5)]
    status = Status.FromString(reply.payload.to_bytes())
    assert (status.server_id, status.model_version, status.live_episodes) == ("scorer-1", model.version, 1)
    assert status.observations == 5 and status.rewards == 5 and status.errors == 0
    assert 0 < status.latency_p50_ms <= status.latency_p99_ms and status.mean_batch_size >= 1
    tokens = [str(r.ok.key_expr) for r in actor_side.liveliness().get(keys.alive_servers(kit.NS), timeout=2)]
    assert tokens == [keys.alive_server(kit.NS, "scorer-1")]


def test_closing_the_server_withdraws_its_token(sessions, kit):
    from vlc_service.server import CriticServer

    server = CriticServer(sessions[0], kit.tiny_model(), namespace=kit.NS, server_id="brief", follow_models=False)
    server.start()
    kit.wait_for_server(sessions[1], "brief")
    server.close()
    time.sleep(0.3)
    assert not [r for r in sessions[1].liveliness().get(keys.alive_servers(kit.NS), timeout=1) if r.ok is not None]


@pytest.mark.parametrize("episodes", [3])
def test_episode_end_frees_state_on_the_server(sessions, serve, kit, episodes):
    server = serve()
    actor = kit.Actor(sessions[1])
    for e in range(episodes):
        for t, frame in enumerate(kit.frames(4, seed=e)):
            actor.send(f"e{e}", t, frame, last=t == 3)
    assert all(isinstance(m, Reward) for m in actor.answers(4 * episodes))
    assert server.scorer.live_episodes == 0


@pytest.mark.parametrize("mib", [32, 64])
def test_a_payload_far_over_the_limit_still_gets_its_error(sessions, serve, kit, mib):
    """Published with BLOCK (as RewardClient does), tens of MiB reach the server, which names its limit."""
    from vlc_client.proto import Error, ErrorCode

    serve(wire=WireLimits(max_payload_bytes=1 << 20))
    actor = kit.Actor(sessions[1])
    obs = actor.observation("big", 0, kit.frames(1)[0])
    obs.caption = "x" * (mib << 20)
    actor.send_raw(obs.SerializeToString())
    (answer,) = actor.answers(1, timeout=30)
    assert isinstance(answer, Error) and answer.code == ErrorCode.ERROR_CODE_PAYLOAD_TOO_LARGE
    assert (answer.episode_id, answer.step) == ("big", 0) and "--max-payload-bytes" in answer.message
    actor.close()
