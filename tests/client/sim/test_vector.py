"""`gymnasium.make_vec("vlc/<task>")`: several sub-envs rewarded by one real server, each its own episodes."""

import gymnasium as gym
import numpy as np
import pytest

import vlc_client.sim  # noqa: F401  (registers the vlc/<task> ids)


def step_a_few(envs, steps=3):
    obs, info = envs.reset(seed=0)
    episodes = list(info["vlc_episode"])
    for _ in range(steps):
        obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
        assert np.isfinite(reward).all() and list(info["model_version"]) == ["vlc-tiny000000"] * envs.num_envs
    return obs, episodes


@pytest.mark.slow
@pytest.mark.parametrize("mode, vector_kwargs", [("sync", {}), ("async", {"context": "spawn"})])
def test_sub_envs_are_rewarded_by_one_server_each_with_its_own_episodes(serve, kit, endpoint, mode, vector_kwargs):
    server = serve(kit.tiny_model())
    envs = gym.make_vec("vlc/reach-v3", num_envs=3, vectorization_mode=mode, vector_kwargs=vector_kwargs,
                        connect=endpoint, namespace=kit.NS)  # fmt: skip
    try:
        obs, episodes = step_a_few(envs)
        assert obs.shape == (3, 39) and len(set(episodes)) == 3  # one episode id per sub-env
        assert not np.allclose(obs[0], obs[1])  # reset(seed=0) seeds them 0, 1, 2: other scenes
        assert server.stats.rewards == 3 * 4  # every sub-env's every step, from this one server
    finally:
        envs.close()


def test_async_sub_envs_forked_from_a_bus_process_fail_clearly_instead_of_hanging(serve, kit, endpoint, capfd):
    """Gymnasium's async default is fork; from a process with sessions open a child's Zenoh hangs
    (it did: past pytest's timeout). Each child now stops at once, saying why and what to pass."""
    serve(kit.tiny_model())
    with pytest.raises((RuntimeError, ConnectionError, EOFError)):  # how Gymnasium reports a dead child
        gym.make_vec("vlc/reach-v3", num_envs=2, vectorization_mode="async", vector_kwargs={"context": "fork"},
                     connect=endpoint, namespace=kit.NS)  # fmt: skip
    assert "pass vector_kwargs={'context': 'spawn'}" in capfd.readouterr().err  # the children's own words
