"""One rollout loop for every policy: real Meta-World episodes, physics only (kept states, no frames)."""

import numpy as np
import pytest

from vlc_client.sim.env import SimState
from vlc_client.sim.rollout import expert_policy, noisy, play

TASK = "reach-v3"


@pytest.fixture(scope="module")
def start(reach_start):
    return reach_start  # reach-v3 on scene 2 of seed 0 (tests/conftest.py)


def test_the_expert_succeeds_and_the_episode_stops_there(start):
    env, obs = start()
    episode = play(env, obs, expert_policy(TASK), 200, stop_on_success=True)
    assert episode.success[-1] and not episode.success[:-1].any()
    assert episode.actions.shape == (episode.length, 4) and episode.actions.dtype == np.float32
    assert len(episode.rewards) == episode.length == len(episode.success) - 1 < 200
    assert np.all(np.abs(episode.actions) <= 1.0)


def test_keep_is_called_after_reset_and_every_nth_step(start):
    env, obs = start()
    every = 4
    episode = play(env, obs, lambda obs, t: np.zeros(4, np.float32), 30, keep=lambda: SimState.capture(env.data),
                   keep_every=every)  # fmt: skip
    assert episode.length == 30
    np.testing.assert_array_equal(episode.kept_steps, np.arange(0, 31, every))  # 0, 4, ..., 28
    assert len(episode.kept) == len(episode.kept_steps)
    assert all(isinstance(state, SimState) for state in episode.kept)
    with pytest.raises(ValueError, match="keep_every"):
        play(env, obs, lambda obs, t: np.zeros(4, np.float32), 3, keep=lambda: None, keep_every=0)


def test_the_policy_sees_the_step_number_and_the_last_observation(start):
    env, obs = start()
    seen = []

    def policy(obs, t):
        seen.append((t, obs.copy()))
        return np.array([0.5, 0.0, 0.0, 0.0], np.float32)

    play(env, obs, policy, 5)
    assert [t for t, _ in seen] == [0, 1, 2, 3, 4]
    hand_x = [o[0] for _, o in seen]
    assert all(b > a for a, b in zip(hand_x, hand_x[1:], strict=False))  # a move along +x moves the hand


def test_stop_on_end_honours_the_envs_time_limit(start):
    env, obs = start()
    limit, env.max_path_length = env.max_path_length, 7
    try:
        ended = play(env, obs, lambda obs, t: np.zeros(4, np.float32), 50, stop_on_end=True)
    finally:
        env.max_path_length = limit
    assert ended.length == 7


def test_noise_zero_is_the_policy_and_noise_one_never_is(start):
    env, obs = start()
    expert = play(env, obs, expert_policy(TASK), 20)
    env, obs = start()
    quiet = play(env, obs, noisy(expert_policy(TASK), 0.0, np.random.default_rng(0)), 20)
    np.testing.assert_array_equal(quiet.actions, expert.actions)
    env, obs = start()
    loud = play(env, obs, noisy(expert_policy(TASK), 1.0, np.random.default_rng(0)), 20)
    assert not np.any(np.all(np.isclose(loud.actions, expert.actions), axis=1))


def test_told_hears_each_steps_success_flag_as_the_episode_records_it(start):
    env, obs = start()
    heard = []
    episode = play(env, obs, expert_policy(TASK), 200, stop_on_success=True, told=heard.append)
    assert heard == list(episode.success[1:]) and heard[-1] and not any(heard[:-1])
