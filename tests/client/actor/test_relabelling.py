"""Rewriting stored critic rewards from a relabel: a real replay buffer and the reward arithmetic."""

import numpy as np
import pytest

from vlc_client.actor.relabelling import EpisodeSlots
from vlc_client.actor.sac import ReplayBuffer
from vlc_client.relabel import RelabelBatch, RelabelledScores
from vlc_client.reward_env import ReturnScaler, VLCRewardEnv


def store(buffer, slots, episode_id, rewards, successes):
    for reward, success in zip(rewards, successes, strict=True):
        slots.add(episode_id, buffer.add(np.zeros(2), np.zeros(1), reward, np.zeros(2), False), success)


def plain_rewards(scores, success):
    return (np.asarray(scores[1:]) - scores[0] + 50 * success).astype(np.float32)


def test_a_relabel_rewrites_the_stored_rewards_of_its_episodes_and_leaves_the_others():
    buffer = ReplayBuffer(2, 1, 100)
    slots = EpisodeSlots(buffer)
    store(buffer, slots, "ep-0", [1.0, 2.0, 3.0], [False, False, True])
    store(buffer, slots, "ep-1", [7.0, 7.0], [False, False])
    batch = RelabelBatch("v2", [RelabelledScores("ep-0", np.array([1.0, 0.5, 0.0, -0.5], np.float32), "v1")])
    assert slots.apply(batch, plain_rewards) == 3
    np.testing.assert_allclose(buffer.rew[:5], [-0.5, -1.0, 48.5, 7.0, 7.0])  # the success term is kept
    assert slots.counts["relabelled_transitions"] == 3 and slots.counts["relabels"] == 1


def test_unknown_and_mismatched_episodes_are_counted_and_left_alone():
    buffer = ReplayBuffer(2, 1, 100)
    slots = EpisodeSlots(buffer)
    store(buffer, slots, "ep-0", [1.0, 2.0], [False, False])
    batch = RelabelBatch("v2", [RelabelledScores("ep-9", np.zeros(3, np.float32), ""),
                                RelabelledScores("ep-0", np.zeros(5, np.float32), "")])  # fmt: skip
    assert slots.apply(batch, plain_rewards) == 0
    np.testing.assert_array_equal(buffer.rew[:2], [1.0, 2.0])
    assert slots.counts["unknown_episodes"] == 1 and slots.counts["mismatched_episodes"] == 1


def test_transitions_the_ring_buffer_overwrote_are_never_rewritten():
    buffer = ReplayBuffer(2, 1, 4)
    slots = EpisodeSlots(buffer)
    store(buffer, slots, "ep-0", [1.0, 2.0, 3.0], [False] * 3)  # slots 0, 1, 2
    store(buffer, slots, "ep-1", [4.0, 5.0], [False] * 2)  # slots 3, 0: ep-0's step 1 is gone
    batch = RelabelBatch("v2", [RelabelledScores("ep-0", np.array([0.0, 10.0, 20.0, 30.0], np.float32), "")])
    assert slots.apply(batch, plain_rewards) == 2
    np.testing.assert_array_equal(buffer.rew, [5.0, 20.0, 30.0, 4.0])
    store(buffer, slots, "ep-2", [6.0] * 3, [False] * 3)  # slots 1, 2, 3: the rest of ep-0 ...
    assert list(slots.episodes) == ["ep-0", "ep-1", "ep-2"]
    store(buffer, slots, "ep-3", [6.0], [False])  # ... and slot 0, ep-1's last: the next episode forgets both
    assert list(slots.episodes) == ["ep-2", "ep-3"]


def test_pending_transitions_are_not_made_trainable_by_a_relabel():
    buffer = ReplayBuffer(2, 1, 10)
    slots = EpisodeSlots(buffer)
    slots.add("ep-0", buffer.add(np.zeros(2), np.zeros(1), 0.0, np.zeros(2), False, ready=False), False)
    batch = RelabelBatch("v2", [RelabelledScores("ep-0", np.array([0.0, 1.0], np.float32), "")])
    assert slots.apply(batch, plain_rewards) == 0 and not buffer.ready[0]


class _NoClient:
    actor_id = "arm"


@pytest.mark.parametrize("normalize", [True, False])
def test_rewards_for_is_combine_at_the_scalers_current_statistics(normalize):
    import gymnasium as gym

    env = VLCRewardEnv(gym.make("MountainCarContinuous-v0"), _NoClient(), "a caption", render=lambda: None,
                       w_vlc=2.0, w_sparse=50.0, normalize=normalize)  # fmt: skip
    for raw in (0.3, -0.1, 0.7):  # some history in the scaler
        env.combine(raw, 0.0, False, False, 0.0, {})
    state = None if env.scaler is None else (env.scaler.returns.mean, env.scaler.returns.var)
    scores = np.array([1.0, 1.2, 0.8], np.float32)
    got = env.rewards_for(scores, np.array([0.0, 1.0]))
    std = 1.0 if env.scaler is None else np.sqrt(env.scaler.returns.var + env.scaler.epsilon)
    np.testing.assert_allclose(got, [2.0 * 0.2 / std, 2.0 * -0.2 / std + 50.0], rtol=1e-5)
    assert state == (None if env.scaler is None else (env.scaler.returns.mean, env.scaler.returns.var))
    assert isinstance(ReturnScaler().scale(np.ones(2)), np.ndarray)
