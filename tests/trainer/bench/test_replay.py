"""vlc_trainer.bench.replay: the scripted and trained policies the probe and the scripts replay."""

import numpy as np
import pytest

from vlc_trainer.bench.replay import StillAfterSuccess, held_share, replay, replay_policy


def test_held_share_counts_from_the_first_success_on():
    assert held_share(np.array([False, False, True, True, False, True])) == 0.75
    assert held_share(np.array([False, True])) == 1.0
    assert held_share(np.zeros(5, bool)) is None


def test_the_still_arm_stops_after_the_success_and_starts_again_on_a_new_episode(reach_start):
    env, _ = reach_start()
    still = replay_policy("still", "reach-v3", env)
    assert isinstance(still, StillAfterSuccess)
    episode = replay(env, still, 150)
    first = int(np.argmax(episode.success))
    assert first > 0 and still.succeeded
    assert np.all(episode.actions[first:] == 0.0)  # told at step `first`: zero action from the next one on
    assert np.any(episode.actions[: first - 1] != 0.0)
    again = replay(env, still, 150)  # step 0 of a new episode forgets the last one's success
    assert np.any(again.actions[0] != 0.0)


def test_a_trained_policy_without_its_run_is_a_clear_error(tmp_path, reach_start):
    env, _ = reach_start()
    with pytest.raises(ValueError, match="no policy.safetensors"):
        replay_policy("sparse", "reach-v3", env, tmp_path / "reach-v3-sparse-0")


def test_random_draws_from_the_seeded_action_space(reach_start):
    env, _ = reach_start()
    env.action_space.seed(3)
    first = replay(env, replay_policy("random", "reach-v3", env), 5).actions
    env.action_space.seed(3)
    again = replay(env, replay_policy("random", "reach-v3", env), 5).actions
    np.testing.assert_array_equal(first, again)
    assert np.all(np.abs(first) <= 1.0) and len({tuple(a) for a in first}) == 5
