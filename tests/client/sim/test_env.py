"""Scenes reproduce, and saved states redraw the same frames: real Meta-World, real rendering."""

import metaworld
import numpy as np
import pytest
from metaworld.policies import ENV_POLICY_MAP
from metaworld.sawyer_xyz_env import SawyerXYZEnv

from vlc_client.sim.env import Scene, SceneBank, SimState, bare_env, make_env, reset_to_scene
from vlc_client.sim.render import FrameRenderer, RenderSpec


def test_scene_numbers_map_onto_mt1_blocks():
    assert Scene.numbered("reach-v3", 0, 0) == Scene("reach-v3", 0, 0)
    assert Scene.numbered("reach-v3", 0, 51) == Scene("reach-v3", 1, 1)
    assert Scene.numbered("reach-v3", 2, 7).mt1_seed != Scene.numbered("reach-v3", 0, 7).mt1_seed


def test_a_scene_is_the_same_initial_state_every_time():
    bank, env = SceneBank(), bare_env("pick-place-v3")
    scene = Scene.numbered("pick-place-v3", 0, 5)
    first = reset_to_scene(env, bank, scene)
    other = reset_to_scene(env, bank, Scene.numbered("pick-place-v3", 0, 6))
    again = reset_to_scene(env, SceneBank(), scene)  # a fresh bank rebuilds the same task
    np.testing.assert_array_equal(first, again)
    assert not np.allclose(first, other)
    # The bank serves exactly MT1's own tasks.
    direct = metaworld.MT1("pick-place-v3", seed=scene.mt1_seed).train_tasks[scene.index]
    env.set_task(direct)
    np.testing.assert_array_equal(env.reset()[0], first)


def test_unknown_task_is_named():
    with pytest.raises(ValueError, match="unknown Meta-World v3 task 'reach'"):
        make_env("reach")


@pytest.mark.parametrize("task", ["drawer-open-v3", "reach-v3"])
def test_restored_states_redraw_the_live_frames(task):
    # drawer-open's reset moves its drawer without a forward pass: frame 0 is the trap.
    bank, env = SceneBank(), bare_env(task)
    scene = Scene.numbered(task, 0, 3)
    obs = reset_to_scene(env, bank, scene)
    expert = ENV_POLICY_MAP[task]()
    with FrameRenderer(env.model, RenderSpec(width=32, height=32)) as renderer:
        live, states = [renderer.render(env.data)], [SimState.capture(env.data)]
        for _ in range(30):
            obs, *_ = env.step(np.clip(expert.get_action(obs), -1, 1))
            live.append(renderer.render(env.data))
            states.append(SimState.capture(env.data))
        assert not np.array_equal(live[0], live[-1])  # the arm moved
        reset_to_scene(env, bank, scene)
        for i in (30, 0, 15):
            states[i].restore(env.model, env.data)
            np.testing.assert_array_equal(renderer.render(env.data), live[i], err_msg=f"step {i}")


def test_make_env_resets_like_any_gymnasium_env_through_a_scene_sequence():
    env = make_env("drawer-open-v3")  # no scene set: what a Gymnasium user writes
    first, info = env.reset()
    assert info["scene"] == Scene.numbered("drawer-open-v3", 0, 0)
    second, info = env.reset()
    assert info["scene"] == Scene.numbered("drawer-open-v3", 0, 1) and not np.allclose(first, second)
    again, _ = env.reset(seed=0)  # a seed restarts the sequence: scene 0 of run 0
    np.testing.assert_array_equal(again, first)
    picked, info = env.reset(options={"scene": 1})
    np.testing.assert_array_equal(picked, second)
    other, info = env.reset(seed=3)
    assert info["scene"] == Scene.numbered("drawer-open-v3", 3, 0) and not np.allclose(other, first)
    obs, *_ = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs.astype(env.observation_space.dtype))


def test_the_widened_space_holds_the_goal_that_metaworlds_own_space_excludes():
    env = make_env("reach-v3")
    obs, _ = env.reset()
    assert not env.metaworld.observation_space.contains(obs)  # Meta-World's defect, still there
    assert env.observation_space.contains(obs)
    np.testing.assert_array_equal(env.observation_space.low[36:39], env.metaworld.goal_space.low)


def test_check_env_passes_on_the_wrapped_env():
    from gymnasium.utils.env_checker import check_env

    check_env(make_env("drawer-open-v3"), skip_render_check=True)


def test_stable_baselines3s_check_env_passes_and_metaworlds_api_stays_reachable():
    """SB3 takes a base env with `compute_reward` for a goal env: make_env is the base, and
    Meta-World's env, its attributes and its reward function stay one step away."""
    from stable_baselines3.common.env_checker import check_env

    env = make_env("reach-v3")
    check_env(env, warn=False)  # raised "Goal conditioned envs ... require ... spaces.Dict" before
    assert env.unwrapped is env and isinstance(env.metaworld, SawyerXYZEnv)
    assert env.unwrapped.model is env.metaworld.model  # read through
    env.unwrapped.max_path_length = 20  # and written through, as on Meta-World's env itself
    assert env.metaworld.max_path_length == 20 and "max_path_length" not in vars(env)
    with pytest.raises(AttributeError, match=r"env.unwrapped.metaworld.compute_reward"):
        env.unwrapped.compute_reward  # noqa: B018
    env.reset()
    reward, *_ = env.metaworld.compute_reward(np.zeros(4), env.metaworld._get_obs())
    assert np.isfinite(reward)
