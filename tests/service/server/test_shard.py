"""Replicas behind a router: every observation answered exactly once, by its actor's owner."""

import pytest

from vlc_client import codec, keys
from vlc_client.bus import BusConfig, open_session
from vlc_client.proto import Reward, ScoreReply, ScoreRequest
from vlc_service.server import CriticServer
from vlc_service.server.shard import Shard

ACTORS = ["actor-a", "actor-b", "actor-c", "actor-d"]


def test_the_shard_rule_gives_every_actor_exactly_one_owner():
    names = [f"reach-v3-{i}-host-{1000 + i}" for i in range(200)]
    for count in (1, 2, 3):
        owners = [[Shard(i, count).owns(name) for i in range(count)] for name in names]
        assert all(sum(row) == 1 for row in owners)
        assert all(any(row[i] for row in owners) for i in range(count))  # nobody idles
    assert {Shard(i, 2).owns(a) for a in ACTORS for i in range(2)} == {True, False}


@pytest.mark.parametrize("text", ["2/2", "1", "a/b", "-1/2", "0/0"])
def test_bad_shards_are_refused(text):
    with pytest.raises(ValueError, match="I/N"):
        Shard.parse(text)


def test_two_replicas_behind_a_router_answer_four_actors_exactly_once(endpoint, kit):
    router = open_session(BusConfig(mode="router", listen=(endpoint,)))
    client = BusConfig(mode="client", connect=(endpoint,))
    sessions, servers, actors = [], [], []
    try:
        for i in range(2):
            sessions.append(open_session(client))
            replica = CriticServer(sessions[-1], kit.tiny_model(), namespace=kit.NS, server_id=f"replica-{i}",
                                   follow_models=False, shard=Shard(i, 2)).start()  # fmt: skip
            servers.append(replica)
        for name in ACTORS:
            sessions.append(open_session(client))
            actors.append(kit.Actor(sessions[-1], name))
        for i in range(2):
            kit.wait_for_server(sessions[-1], f"replica-{i}")
        video = kit.frames(6)
        for t in range(6):
            for actor in actors:
                actor.send("e", t, video[t], last=t == 5)
        for actor in actors:
            answers = actor.answers(6)
            assert all(isinstance(m, Reward) for m in answers), answers
            assert [m.step for m in answers] == list(range(6))
            assert actor.nothing_more()  # no second answer from the other replica
        owned = [sum(Shard(i, 2).owns(a) for a in ACTORS) for i in range(2)]
        assert [s.stats.rewards for s in servers] == [6 * n for n in owned]
        # A score query reaches one replica (complete queryables), not both.
        request = ScoreRequest(caption=kit.CAPTION, frames=[codec.encode_rgb8(f) for f in video])
        replies = list(sessions[-1].get(keys.score(kit.NS), payload=request.SerializeToString(), timeout=5))
        assert len(replies) == 1 and len(ScoreReply.FromString(replies[0].ok.payload.to_bytes()).scores) == 6
    finally:
        for actor in actors:
            actor.close()
        for server in servers:
            server.close()
        for session in sessions:
            session.close()
        router.close()
