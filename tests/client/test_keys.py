import pytest

from vlc_client import keys


def test_keys_follow_the_design_table():
    assert keys.obs("default", "a0") == "vlc/default/obs/a0"
    assert keys.obs_all("default") == "vlc/default/obs/*"
    assert keys.reward("lab", "a0") == "vlc/lab/reward/a0"
    assert keys.error("lab", "a0") == "vlc/lab/error/a0"
    assert keys.score("lab") == "vlc/lab/score"
    assert keys.status("lab") == "vlc/lab/status"
    assert keys.alive_server("lab", "s1") == "vlc/lab/alive/server/s1"
    assert keys.alive_servers("lab") == "vlc/lab/alive/server/*"
    assert keys.model_announce("lab").startswith("vlc/lab/model/")
    assert keys.model_chunk("lab").startswith("vlc/lab/model/")


@pytest.mark.parametrize("bad", ["", "a/b", "*", "**", "$*", "a b", "a?", "a#", "x" * 129])
def test_names_that_would_widen_or_escape_a_key_are_rejected(bad):
    with pytest.raises(ValueError, match="invalid actor id"):
        keys.obs("default", bad)


def test_actor_of_reads_the_last_chunk():
    assert keys.actor_of(keys.obs("default", "actor-3")) == "actor-3"
    with pytest.raises(ValueError):
        keys.actor_of("vlc/default/status")


def test_one_subscription_covers_an_actors_rewards_and_errors():
    import zenoh

    answers = zenoh.KeyExpr(keys.answers("default", "arm-1"))
    for key in (keys.reward("default", "arm-1"), keys.error("default", "arm-1")):
        assert answers.intersects(zenoh.KeyExpr(key))
    assert not answers.intersects(zenoh.KeyExpr(keys.reward("default", "arm-2")))
    assert [keys.kind_of(keys.obs("default", "arm-1")), keys.kind_of(keys.error("default", "arm-1"))] == [
        "obs",
        "error",
    ]


def test_an_actors_answers_never_match_its_episodes_for_the_loop():
    import zenoh

    answers = zenoh.KeyExpr(keys.answers("default", "arm-1"))
    episode = zenoh.KeyExpr(keys.loop_episode("default", "arm-1"))
    assert str(episode) == "vlc/default/loop/episode/arm-1"
    assert not answers.intersects(episode)
    assert zenoh.KeyExpr(keys.loop_episodes("default")).intersects(episode)


def test_relabels_reach_only_their_actor_and_never_its_answers_or_the_loops_episodes():
    import zenoh

    relabel = zenoh.KeyExpr(keys.loop_relabel("default", "arm-1"))
    assert str(relabel) == "vlc/default/loop/relabel/arm-1"
    assert not zenoh.KeyExpr(keys.answers("default", "arm-1")).intersects(relabel)
    assert not zenoh.KeyExpr(keys.loop_episodes("default")).intersects(relabel)
    assert not zenoh.KeyExpr(keys.loop_relabel("default", "arm-2")).intersects(relabel)


def test_an_actors_pattern_stays_one_chunk_under_obs():
    assert keys.obs_matching("lab", "*") == keys.obs_all("lab")
    assert keys.obs_matching("lab", "reach-v3-$*") == "vlc/lab/obs/reach-v3-$*"
    assert keys.obs_matching("lab", "a0") == keys.obs("lab", "a0")
    for bad in ("", "**", "a/b", "*/reward", "a b", "a?"):
        with pytest.raises(ValueError, match="invalid actors pattern"):
            keys.obs_matching("lab", bad)
