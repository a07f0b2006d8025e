"""RewardClient against a real CriticServer on loopback: matching, futures, errors, no hangs."""

import time

import pytest

from vlc_client.proto import ErrorCode
from vlc_client.reward_client import CriticError, NoServerError, PayloadTooLarge, RewardClient, RewardTimeout
from vlc_service.settings import WireLimits


def test_no_server_is_a_clear_error_within_the_wait_not_a_hang(sessions):
    started = time.monotonic()
    with pytest.raises(NoServerError, match="no vlc-server on namespace 'test'"):
        RewardClient(sessions[1], "arm-0", "test", wait_for_server=0.5)
    assert time.monotonic() - started < 3


def test_blocking_and_future_rewards_match_their_steps(sessions, serve, kit):
    model = kit.tiny_model()
    serve(model, server_id="s0")
    video = kit.frames(8)
    with RewardClient(sessions[1], "arm-0", kit.NS) as client:
        assert client.servers() == ["s0"]
        first = client.reward("ep", 0, video[0], kit.CAPTION)
        futures = [client.submit("ep", t, video[t], kit.CAPTION, last=t == 7) for t in range(1, 8)]
        results = [first] + [f.result(timeout=10) for f in futures]
        assert [r.step for r in results] == list(range(8)) and results[0].reward == 0
        expected = model.score_video(video, kit.CAPTION)
        assert [r.score for r in results] == pytest.approx(expected.tolist(), abs=1e-5)
        assert all(r.model_version == model.version and r.latency_s > 0 for r in results)
        assert client.pending == 0


def test_an_error_answer_fails_that_future_with_the_servers_code(sessions, serve, kit):
    serve()
    with RewardClient(sessions[1], "arm-0", kit.NS) as client:
        with pytest.raises(CriticError, match="UNKNOWN_EPISODE") as caught:
            client.reward("never-started", 4, kit.frames(1)[0], kit.CAPTION)
        assert caught.value.code == ErrorCode.ERROR_CODE_UNKNOWN_EPISODE and caught.value.step == 4
        assert client.reward("fine", 0, kit.frames(1)[0], kit.CAPTION).step == 0  # and it goes on


def test_a_server_that_goes_away_fails_waiting_futures_at_once(sessions, serve, kit):
    server = serve(server_id="doomed")
    client = RewardClient(sessions[1], "arm-0", kit.NS, timeout=30)
    server.close()  # withdraws the token
    started = time.monotonic()
    deadline = started + 5
    while client.servers() and time.monotonic() < deadline:
        time.sleep(0.02)
    with pytest.raises(NoServerError):
        client.reward("ep", 0, kit.frames(1)[0], kit.CAPTION)
    assert time.monotonic() - started < 5
    client.close()


def test_a_silent_server_times_out_instead_of_hanging(sessions, kit):
    # A liveliness token without a server behind it: the client must give up on its own.
    token = sessions[0].liveliness().declare_token("vlc/test/alive/server/mute")
    with RewardClient(sessions[1], "arm-0", kit.NS, timeout=0.5) as client:
        with pytest.raises(RewardTimeout, match="within 0.5 s"):
            client.reward("ep", 0, kit.frames(1)[0], kit.CAPTION)
        assert client.pending == 0
    token.undeclare()


def test_waiting_futures_fail_when_the_last_server_token_goes(sessions, kit):
    token = sessions[0].liveliness().declare_token("vlc/test/alive/server/mute")
    with RewardClient(sessions[1], "arm-0", kit.NS, timeout=30) as client:
        future = client.submit("ep", 0, kit.frames(1)[0], kit.CAPTION)
        token.undeclare()
        assert isinstance(future.exception(timeout=5), NoServerError)
        assert client.pending == 0


def test_a_replica_that_goes_fails_the_episodes_it_may_hold_and_keeps_the_survivors(sessions, kit):
    # Two replicas (tokens with no server behind them). An episode whose step 0 is still in flight
    # may have gone to the one that dies; the survivor took it for the dead one's, so no answer
    # would ever come: it must fail at once, not time out. The survivor's episode waits on.
    tokens = [sessions[0].liveliness().declare_token(f"vlc/test/alive/server/mute{i}") for i in range(2)]
    with RewardClient(sessions[1], "arm-0", kit.NS, timeout=30) as client:
        client._served_by["kept"] = "mute1"  # as if mute1 had answered its step 0
        kept = client.submit("kept", 1, kit.frames(1)[0], kit.CAPTION)
        new = client.submit("new", 0, kit.frames(1)[0], kit.CAPTION)
        tokens[0].undeclare()
        assert isinstance(new.exception(timeout=5), NoServerError)
        time.sleep(0.2)
        assert not kept.done() and client.pending == 1
    tokens[1].undeclare()


def test_status_tells_the_actor_what_to_render(sessions, serve, kit):
    from vlc_client.render_spec import RenderSpec

    model = kit.tiny_model()
    model.config = model.config.replace(render=RenderSpec.from_dict({"camera": "corner", "width": 32, "height": 32}))
    serve(model, server_id="s-render")
    with RewardClient(sessions[1], "arm-0", kit.NS) as client:
        status = client.status()
        assert status.model_version == model.version
        assert RenderSpec.served_in(status) == RenderSpec(camera="corner", width=32, height=32)


@pytest.mark.parametrize("mib", [32, 64])
def test_an_observation_over_the_servers_limit_is_refused_before_it_is_sent(sessions, serve, kit, mib):
    server = serve(wire=WireLimits(max_payload_bytes=1 << 20))
    frame = kit.frames(1)[0]
    with RewardClient(sessions[1], "arm-0", kit.NS) as client:
        with pytest.raises(PayloadTooLarge, match=r"the server accepts at most 1048576 \(its --max-payload-bytes\)"):
            client.submit("ep", 0, frame, "x" * (mib << 20))
        assert client.pending == 0 and server.stats.observations == 0  # nothing left the client
        assert client.reward("ep", 0, frame, kit.CAPTION).step == 0  # and the episode starts cleanly


def test_the_first_observation_of_a_session_that_just_opened_is_answered(sessions, serve, kit, endpoint):
    """First contact: a fresh session publishes at once; the client waits for the route, so nothing is lost."""
    from vlc_client.bus import BusConfig, open_session

    serve()
    frame = kit.frames(1)[0]
    for i in range(20):
        session = open_session(BusConfig(connect=(endpoint,)))
        try:
            with RewardClient(session, f"fresh-{i}", kit.NS, timeout=5.0) as client:
                assert client.reward("ep", 0, frame, kit.CAPTION).step == 0
        finally:
            session.close()
