"""`gymnasium.make("vlc/<task>")`: a VLC-rewarded Meta-World env against a real server on loopback."""

import gymnasium as gym
import numpy as np
import pytest

import vlc_client.sim  # noqa: F401  (registers the vlc/<task> ids)
from vlc_client.render_spec import RenderSpec
from vlc_client.sim import MW50, caption_of


def tiny_with_render(kit):
    model = kit.tiny_model()
    assert model.config.render == RenderSpec.from_dict({"camera": "corner", "width": 32, "height": 32})
    return model  # the env renders what the server's render spec says: corner, 32 px


def test_every_mw50_task_has_an_id():
    assert all(f"vlc/{task}" in gym.registry for task in MW50)


def test_gymnasium_make_opens_its_own_client_and_gets_rewards(serve, kit, endpoint):
    serve(tiny_with_render(kit))
    env = gym.make("vlc/drawer-open-v3", connect=endpoint, namespace=kit.NS, w_sparse=10.0)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs) and info["vlc_episode"]
    raw = []
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        raw.append(info["vlc_raw_reward"])
        assert np.isfinite(reward) and info["model_version"] == "vlc-tiny000000"
    assert len(set(raw)) > 1  # the frames moved, the critic saw them
    assert env.get_wrapper_attr("caption") == caption_of("drawer-open-v3")  # the task's own caption
    session = env.get_wrapper_attr("client").session
    env.close()
    assert session.is_closed()  # the env opened it, the env closed it


def test_check_env_passes_on_the_vlc_rewarded_env(serve, kit, sessions):
    from gymnasium.utils.env_checker import check_env

    from vlc_client.reward_client import RewardClient
    from vlc_client.sim.registration import make_vlc_env

    serve(tiny_with_render(kit))
    with RewardClient(sessions[1], "arm-check", kit.NS) as client:
        # As a user makes it: unscaled by default, since the running return scaling makes a reward
        # depend on the episodes before it (as Gymnasium's NormalizeReward), which check_env rejects.
        env = make_vlc_env("reach-v3", client=client)
        check_env(env, skip_render_check=True)
        env.close()
        assert not sessions[1].is_closed()  # a client it was given stays open


def test_both_checkers_pass_on_vlc_task_as_a_user_makes_it(serve, kit, endpoint):
    """gymnasium.make, as the README's line: Gymnasium's check_env and Stable-Baselines3's (which
    took Meta-World's `compute_reward` for a goal env's before make_env became the base env)."""
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    serve(tiny_with_render(kit))
    env = gym.make("vlc/reach-v3", connect=endpoint, namespace=kit.NS)
    check_env(env.unwrapped, skip_render_check=True)  # Gymnasium's advice: the base env
    check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=False)
    assert env.unwrapped.metaworld.model is env.unwrapped.model  # Meta-World's API through unwrapped
    env.close()


def test_the_scaling_wrapper_gives_the_paper_reward_the_actor_computes_inside(serve, kit, sessions):
    from vlc_client.reward_client import RewardClient
    from vlc_client.reward_env import NormalizeVLCReward
    from vlc_client.sim.registration import make_vlc_env

    serve(tiny_with_render(kit))
    actions = np.random.default_rng(0).uniform(-1, 1, (6, 4)).astype(np.float32)
    rewards = {}
    with RewardClient(sessions[1], "arm-scale", kit.NS) as client:
        for how in ("wrapper", "inside"):
            env = make_vlc_env("reach-v3", client=client, normalize=how == "inside", w_sparse=10.0)
            env = NormalizeVLCReward(env) if how == "wrapper" else env
            env.reset(seed=0)
            rewards[how] = [env.step(a)[1] for a in actions]
            env.close()
        scaled = make_vlc_env("reach-v3", client=client, normalize=True)
        with pytest.raises(ValueError, match="scaling twice"):
            NormalizeVLCReward(scaled)
        scaled.close()
    np.testing.assert_allclose(rewards["wrapper"], rewards["inside"], rtol=1e-6)  # the same frames, the same sum
    assert len(set(rewards["wrapper"])) > 1


def test_a_server_that_is_not_there_is_named(endpoint):
    from vlc_client.reward_client import NoServerError

    with pytest.raises(NoServerError, match="no vlc-server"):
        gym.make("vlc/reach-v3", connect=endpoint, namespace="nobody-here")
