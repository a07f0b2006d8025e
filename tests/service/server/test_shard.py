"""Replicas behind a router: every observation answered exactly once, by its actor's owner."""

import pytest

from vlc_client import codec, keys
from vlc_client.bus import BusConfig, open_session
from vlc_client.proto import Reward, ScoreReply, ScoreRequest
from vlc_service.server import CriticServer
from vlc_service.server.shard import PassedOver, Shard, owner

ACTORS = ["actor-a", "actor-b", "actor-c", "actor-d"]


def test_the_shard_rule_gives_every_actor_exactly_one_owner():
    names = [f"reach-v3-{i}-host-{1000 + i}" for i in range(200)]
    for count in (1, 2, 3):
        owners = [[Shard(i, count).owns(name) for i in range(count)] for name in names]
        assert all(sum(row) == 1 for row in owners)
        assert all(any(row[i] for row in owners) for i in range(count))  # nobody idles
    assert {Shard(i, 2).owns(a) for a in ACTORS for i in range(2)} == {True, False}


@pytest.mark.parametrize("text", ["2/2", "1", "a/b", "-1/2", "0/0", "automatic"])
def test_bad_shards_are_refused(text):
    with pytest.raises(ValueError, match="I/N"):
        Shard.parse(text)


def test_rendezvous_moves_only_the_dead_replicas_actors_and_spreads_them():
    names = [f"reach-v3-{i}-host-{1000 + i}" for i in range(600)]
    three = {"r0", "r1", "r2"}
    before = {n: owner(n, three) for n in names}
    assert all(120 < list(before.values()).count(r) < 280 for r in three)  # about a third each
    after = {n: owner(n, three - {"r1"}) for n in names}
    assert all(after[n] == before[n] for n in names if before[n] != "r1")  # nobody else moves
    moved = [after[n] for n in names if before[n] == "r1"]
    assert 0.3 < moved.count("r0") / len(moved) < 0.7  # and the moved ones split evenly


def live_share(me, *others):
    share = Shard.parse("auto")
    share.me = me
    for other in others:
        share.joined(other)
    return share


def test_a_live_share_keeps_an_episode_on_its_replica_while_that_one_lives():
    a, b = live_share("a", "b"), live_share("b", "a")
    actor = next(n for n in (f"actor-{i}" for i in range(100)) if owner(n, {"a", "b"}) == "a")
    assert a.owns(actor) and not b.owns(actor)  # a new episode: its rendezvous owner
    assert b.owns(actor, served_by="b") and not a.owns(actor, served_by="b")  # a running one stays put
    b.left("a")  # a is gone: its episodes go to the actor's owner among the living, b
    assert b.owns(actor, served_by="a") and b.owns(actor)


def test_a_survivor_takes_back_the_recent_first_steps_it_passed_over_when_their_replica_leaves(sessions, kit):
    """The client may see a replica's token go, and start a new episode, before a survivor does:
    the survivor must not leave that step 0 unanswered (the fresh-clone CI saw a 5 s gap)."""
    import time

    from vlc_service.server import shard

    survivor = CriticServer(sessions[0], kit.tiny_model(), namespace=kit.NS, server_id="b", follow_models=False,
                            shard=Shard.parse("auto")).start()  # fmt: skip
    dying = sessions[1].liveliness().declare_token(keys.alive_server(kit.NS, "a"))  # a replica that is only a token
    names = [f"actor-{i}" for i in range(100)]
    stale, fresh = [kit.Actor(sessions[1], n) for n in names if owner(n, {"a", "b"}) == "a"][:2]
    try:
        deadline = time.monotonic() + 5
        while "a" not in survivor.shard.live and time.monotonic() < deadline:
            time.sleep(0.02)
        assert "a" in survivor.shard.live
        video = kit.frames(1)
        stale.send("e0", 0, video[0])
        time.sleep(shard.PASSED_OVER_S + 0.2)  # too old to be taken back: its replica had a second to answer
        fresh.send("e0", 0, video[0])
        assert stale.nothing_more(0.2) and fresh.nothing_more(0.2)  # both passed over to "a"
        dying.undeclare()
        [answer] = fresh.answers(1, timeout=5)
        assert isinstance(answer, Reward) and answer.step == 0 and answer.server_id == "b"
        assert stale.nothing_more(0.3)
    finally:
        stale.close()
        fresh.close()
        survivor.close()


class OnlyMine:
    """A shard policy of the test's own: the server asks it, and knows no other rule."""

    shared = True

    def __init__(self):
        self.started, self.passed = None, []

    def start(self, session, namespace, me, take_back):
        self.started, self.take_back = (namespace, me), take_back
        return []

    def owns(self, actor_id, served_by=""):
        return actor_id.startswith("mine")

    def passed_over(self, actor_id, payload, t_ns, served_by):
        self.passed.append(PassedOver(actor_id, payload, t_ns))


def test_the_server_is_handed_its_shard_policy_and_answers_what_it_owns(sessions, serve, kit):
    policy = OnlyMine()
    serve(shard=policy, server_id="only-mine")
    mine, theirs = kit.Actor(sessions[1], "mine-0"), kit.Actor(sessions[1], "theirs-0")
    try:
        assert policy.started == (kit.NS, "only-mine")
        video = kit.frames(2)
        theirs.send("e", 0, video[0])
        mine.send("e", 0, video[0])
        [answer] = mine.answers(1)
        assert isinstance(answer, Reward) and theirs.nothing_more(0.3)
        assert [a.actor_id for a in policy.passed] == ["theirs-0"]
        policy.take_back(policy.passed)  # what a policy hands back is answered like a new arrival
        [taken] = theirs.answers(1)
        assert isinstance(taken, Reward) and taken.step == 0
    finally:
        mine.close()
        theirs.close()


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


@pytest.mark.slow
def test_a_killed_replica_moves_its_actors_to_the_survivor_within_seconds(endpoint, kit, tmp_path):
    """Real processes: a router, two --shard auto replicas, four vlc-actors; kill -9 one replica."""
    import json
    import signal
    import subprocess
    import sys
    import threading
    import time

    import torch

    from vlc_client import server_process
    from vlc_client.reward_client import CriticError, NoServerError, RewardClient, RewardTimeout
    from vlc_service import checkpoint
    from vlc_service.model import Critic, ModelConfig

    torch.manual_seed(0)
    checkpoint.save(tmp_path / "tiny", Critic(ModelConfig.tiny()), extra={"render": {"width": 32, "height": 32}})
    router = subprocess.Popen([sys.executable, "-m", "vlc_service.router", "--listen", endpoint],
                              stdout=subprocess.PIPE, text=True)  # fmt: skip
    assert "routing on" in router.stdout.readline()
    client = ["--mode", "client", "--connect", endpoint, "--namespace", kit.NS]
    replicas = {r: server_process.start_server(["--checkpoint", str(tmp_path / "tiny"), *client, "--server-id", r,
                                                "--shard", "auto", "--log-level", "warning"])
                for r in ("r0", "r1")}  # fmt: skip
    session = open_session(BusConfig(mode="client", connect=(endpoint,)))
    for r, process in replicas.items():
        server_process.wait_for_server(session, kit.NS, process, server_id=r, timeout=120)
    names = [f"actor-{i}" for i in range(40)]
    victims = [n for n in names if owner(n, {"r0", "r1"}) == "r0"][:2]  # two actors on the replica to kill
    others = [n for n in names if owner(n, {"r0", "r1"}) == "r1"][:2]
    # 600 steps each: about 30 ms of offscreen rendering per step, 4 actors, 2 replicas and the probe on
    # 2 cores, so well past the kill at 8 s (3000 steps took 255-300 s, past the old 240 s wait).
    actors = [subprocess.Popen([sys.executable, "-m", "vlc_client.actor.cli", "--task", "reach-v3", "--reward", "vlc",
                                *client, "--actor-id", name, "--total-steps", "600", "--learning-starts", "600",
                                "--max-episode-steps", "50", "--eval-every", "0", "--eval-episodes", "1",
                                "--sac.hidden", "32", "32", "--out", str(tmp_path / name)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
              for name in victims + others]  # fmt: skip
    times: list[tuple[float, str]] = []  # a probe actor in this process, on r0 too: when each reward came, from whom

    def probe(stop: threading.Event, name: str) -> None:
        frames, episode = kit.frames(50), 0
        with RewardClient(session, name, kit.NS, timeout=5.0) as critic:
            while not stop.is_set():
                try:
                    for t in range(50):
                        result = critic.reward(f"e{episode}", t, frames[t], kit.CAPTION, last=t == 49)
                        times.append((time.monotonic(), result.server_id))
                except (CriticError, NoServerError, RewardTimeout):
                    pass
                episode += 1

    stop = threading.Event()
    prober = threading.Thread(target=probe, args=(stop, [n for n in names if owner(n, {"r0", "r1"}) == "r0"][2]))
    prober.start()
    try:
        time.sleep(8)  # the actors are stepping on both replicas
        assert all(actor.poll() is None for actor in actors)  # all mid-run
        replicas["r0"].send_signal(signal.SIGKILL)
        killed = time.monotonic()
        for actor in actors:
            out, err = actor.communicate(timeout=300)
            assert actor.returncode == 0, err[-2000:]
        stop.set()
        prober.join(timeout=30)
        assert {server for _, server in times if _ < killed} == {"r0"}  # the probe was r0's
        first = min(t for t, server in times if server == "r1")
        gap = first - killed
        print(f"failover gap: {gap:.2f} s from kill -9 of r0 to the probe's first reward from r1")
        assert gap < 5.0
        for name in victims + others:
            summary = json.loads((tmp_path / name / "policy.json").read_text())
            assert summary["steps"] == 600 and summary["critic_losses"] == 0, (name, summary)
            if name in others:
                assert summary["episodes_moved"] == 0, (name, summary)  # the survivor's actors never noticed
    finally:
        stop.set()
        for process in [*actors, *replicas.values(), router]:
            if process.poll() is None:
                process.kill()
            process.wait()
        session.close()
