"""Plans and the searches over them: no simulator, just the arithmetic."""

import numpy as np
import pytest

from vlc_trainer.search.plans import ACTION_DIM, CMASearch, PlanSpace, RandomSearch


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
