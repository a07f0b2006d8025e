import numpy as np
import pytest

from vlc_trainer.datagen.policies import PolicySpec, rollout

TASK = "reach-v3"


@pytest.fixture(scope="module")
def start(reach_start):
    return reach_start  # reach-v3 on scene 2 of seed 0 (tests/conftest.py)


def run(start, policy, seed=0, max_steps=200):
    env, obs = start()
    return rollout(env, obs, TASK, policy, np.random.default_rng(seed), max_steps, stop_on_success=True)


def test_names():
    assert [PolicySpec(k).name for k in ("expert", "noisy", "expert-stopped")] == [
        "expert",
        "noisy-0.7",
        "expert-stopped",
    ]
    assert PolicySpec("noisy", 0.25).name == "noisy-0.25"
    with pytest.raises(ValueError, match="unknown policy kind"):
        PolicySpec("random")
    with pytest.raises(ValueError, match="noise probability"):
        PolicySpec("noisy", 1.5)


def test_expert_succeeds_and_stops_there(start):
    expert = run(start, PolicySpec("expert"))
    assert expert.success[-1] and not expert.success[:-1].any()
    assert len(expert.states) == expert.length + 1 == len(expert.success)


def test_noise_zero_is_the_expert_and_noise_one_never_is(start):
    expert = run(start, PolicySpec("expert"))
    np.testing.assert_array_equal(run(start, PolicySpec("noisy", 0.0)).actions, expert.actions)
    random = run(start, PolicySpec("noisy", 1.0), max_steps=20)
    assert not np.any(np.all(np.isclose(random.actions, expert.actions[:20]), axis=1))


def test_expert_stopped_is_the_experts_episode_cut_before_success(start):
    expert = run(start, PolicySpec("expert"))
    for seed in range(3):
        stopped = run(start, PolicySpec("expert-stopped"), seed=seed)
        assert 0.5 * expert.length - 1 <= stopped.length <= 0.9 * expert.length
        assert not stopped.success.any()
        np.testing.assert_array_equal(stopped.actions, expert.actions[: stopped.length])
