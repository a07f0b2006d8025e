"""Plans and the searches over them: the arithmetic, and one waypoint plan in the real simulator."""

import numpy as np
import pytest

from vlc_trainer.search.plans import ACTION_DIM, WORKSPACE_HIGH, WORKSPACE_LOW, CMASearch, PlanSpace, RandomSearch


def test_a_plan_holds_each_action_for_its_steps_clipped_to_the_box():
    space = PlanSpace(segments=3, hold=4)
    plan = np.array([2.0, -0.5, 0.0, 1.0, 0.1, 0.2, 0.3, -3.0, 0.0, 0.0, 0.5, 0.5])
    actions = space.actions(plan)
    assert actions.shape == (12, ACTION_DIM) and space.dim == 12 and space.steps == 12
    np.testing.assert_allclose(actions[:4], np.tile([1.0, -0.5, 0.0, 1.0], (4, 1)))  # 2.0 clipped to 1
    np.testing.assert_allclose(actions[4:8], np.tile([0.1, 0.2, 0.3, -1.0], (4, 1)))
    with pytest.raises(ValueError, match=r"shape \(12,\)"):
        space.actions(np.zeros(8))
    with pytest.raises(ValueError, match="segment"):
        PlanSpace(segments=0)


def test_cma_es_climbs_a_smooth_objective_inside_the_box_and_random_search_does_not_learn():
    space = PlanSpace(segments=2, hold=1)
    target = np.array([0.6, -0.4, 0.2, 0.9, -0.7, 0.1, 0.5, -0.2])

    def value(plan):
        return -float(np.sum((plan - target) ** 2))

    def best_after(search, generations):
        best = -np.inf
        for _ in range(generations):
            plans = search.ask()
            assert all(p.shape == (space.dim,) and np.all(np.abs(p) <= 1.0) for p in plans)
            values = [value(p) for p in plans]
            search.tell(plans, values)
            best = max(best, *values)
        return best

    cma, uniform = best_after(CMASearch(space, 12, seed=0), 30), best_after(RandomSearch(space, 12, seed=0), 30)
    assert cma > -0.01 and uniform < cma


def test_the_same_seed_asks_for_the_same_plans_while_told_the_same_values():
    space = PlanSpace(segments=2, hold=1)
    a, b = CMASearch(space, 6, seed=3), CMASearch(space, 6, seed=3)
    for _ in range(3):
        pa, pb = a.ask(), b.ask()
        np.testing.assert_array_equal(np.stack(pa), np.stack(pb))
        values = [float(p.sum()) for p in pa]
        a.tell(pa, values)
        b.tell(pb, values)
    np.testing.assert_array_equal(np.stack(RandomSearch(space, 4, 1).ask()), np.stack(RandomSearch(space, 4, 1).ask()))


def test_a_waypoint_plan_steers_the_observed_hand_to_each_target_with_its_gripper():
    space = PlanSpace(segments=2, hold=5, kind="waypoints")
    plan = np.array([0.0, 0.0, 0.0, -1.0, 1.0, -1.0, 2.0, 0.5])  # centre, gripper open; a corner (z clipped), 0.5
    targets = space.targets(plan)
    np.testing.assert_allclose(targets[0], (WORKSPACE_LOW + WORKSPACE_HIGH) / 2)
    np.testing.assert_allclose(targets[1], [WORKSPACE_HIGH[0], WORKSPACE_LOW[1], WORKSPACE_HIGH[2]])
    act = space.policy(plan)
    near = targets[0] + np.array([0.01, 0.0, -0.02])  # 1 cm past in x, 2 cm short in z
    np.testing.assert_allclose(act(np.append(near, 0.0), 0), [-0.25, 0.0, 0.5, -1.0], atol=1e-6)
    far = act(np.append(targets[1] - 1.0, 0.0), 7)  # second segment, a metre away on each axis: saturates
    np.testing.assert_allclose(far, [1.0, 1.0, 1.0, 0.5], atol=1e-6)
    assert act(np.append(targets[1], 0.0), 99)[:3].tolist() == [0.0, 0.0, 0.0]  # past the end: the last target
    with pytest.raises(ValueError, match="policy"):
        space.actions(plan)
    with pytest.raises(ValueError, match="plan kind"):
        PlanSpace(kind="splines")


def test_a_held_plan_policy_plays_its_actions_whatever_the_observation():
    space = PlanSpace(segments=2, hold=3)
    plan = np.array([0.5, 0.0, -0.5, 1.0, 0.0, 1.0, 0.0, -1.0])
    act = space.policy(plan)
    played = np.stack([act(np.zeros(39), t) for t in range(space.steps)])  # (6, 4)
    np.testing.assert_array_equal(played, space.actions(plan))


def test_a_waypoint_plan_gets_the_real_hand_to_its_target_in_meta_world():
    from vlc_client.sim.env import Scene, SceneBank, bare_env, reset_to_scene

    space = PlanSpace(segments=1, hold=60, kind="waypoints")
    plan = np.array([0.4, 0.6, -0.2, -1.0])  # 18 cm right, 16 cm forward, 3 cm down of the centre
    env = bare_env("reach-v3")
    env.max_path_length = space.steps
    obs = reset_to_scene(env, SceneBank(), Scene.numbered("reach-v3", 10_000, 0))
    act = space.policy(plan)
    for t in range(space.steps):
        obs, *_ = env.step(act(obs, t))
    assert np.linalg.norm(obs[:3] - space.targets(plan)[0]) < 0.01  # within a centimetre
