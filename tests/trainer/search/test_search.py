"""Searching one (task, scene) against a real vlc-server (a subprocess serving the tiny tower
critic), real Meta-World physics and real offscreen rendering at the critic's 32 px."""

import numpy as np
import pytest

from vlc_client.reward_weights import W_SPARSE
from vlc_client.sim.env import Scene
from vlc_client.tasks import caption_of
from vlc_service import checkpoint
from vlc_service.streaming import LoadedModel
from vlc_trainer.search import OBJECTIVES
from vlc_trainer.search.options import SearchOptions
from vlc_trainer.search.plans import PlanSpace
from vlc_trainer.search.rollouts import Rollout, RolloutJob
from vlc_trainer.search.search import PairSearch, SearchSettings, exploit, objective_value
from vlc_trainer.search.served import ServedSearch

SPACE = PlanSpace(segments=2, hold=6)  # 12 steps
TASK = "reach-v3"


@pytest.fixture(scope="module")
def served(tiny_tower):
    _, path = tiny_tower
    with ServedSearch(path, SearchOptions(segments=2, hold=6, frame_every=3, workers=0)) as served:
        yield served, path


@pytest.mark.slow  # the tiny tower critic trained and served: about a minute here
def test_a_rollout_repeats_and_is_scored_as_the_critic_scores_its_frames(served):
    served, path = served
    scene = Scene.numbered(TASK, 10_000, 0)
    plan = np.array([0.5, -0.2, 0.3, 1.0, -0.4, 0.6, -0.1, -1.0])
    first, again = served.pool.run([RolloutJob(TASK, scene, plan, frames=True), RolloutJob(TASK, scene, plan)])
    assert first.success.shape == (13,) and first.dense.shape == (12,)
    np.testing.assert_array_equal(first.frame_steps, [0, 3, 6, 9, 12])
    assert first.frames.shape == (5, 32, 32, 3) and len(first.states) == 5
    np.testing.assert_array_equal(first.dense, again.dense)  # the same scene and plan: the same physics
    np.testing.assert_allclose(first.scores, again.scores, atol=1e-6)
    model, config = checkpoint.load(path)
    local = LoadedModel(model, config.version, config).score_video(first.frames, caption_of(TASK))  # (5,)
    np.testing.assert_allclose(first.scores, local, atol=1e-4)  # the server scored these frames, whole
    assert first.critic_return == pytest.approx(float(np.mean(local - local[0])), abs=1e-4)
    physics_only = served.pool.run([RolloutJob(TASK, scene, plan, score=False)])[0]
    assert physics_only.scores is None and len(physics_only.frame_steps) == 0
    np.testing.assert_array_equal(physics_only.dense, first.dense)  # rendering does not move the physics


@pytest.mark.slow
def test_a_pair_search_reads_every_objective_at_each_budget_and_shares_rollouts(served):
    served, _ = served
    settings = SearchSettings(SPACE, population=4, generations=2, budgets=(1, 2), seed=0)
    search = PairSearch(served.pool, TASK, Scene.numbered(TASK, 10_000, 1), settings)
    result = search.run(OBJECTIVES, keep_plans=3)
    assert set(result["budgets"]) == {"4", "8"}
    for row in result["budgets"].values():
        assert set(OBJECTIVES) <= set(row)
        assert all("critic_return" in row[o] for o in OBJECTIVES)  # the dense optimum is scored too
    later, earlier = result["budgets"]["8"], result["budgets"]["4"]
    for objective in OBJECTIVES:  # more plans can only find a better optimum of its own objective
        assert later[objective]["value"] >= earlier[objective]["value"] - 1e-9
    # every objective's 8 plans + the expert, less what the searches shared (critic+sparse and sparse start as critic)
    assert result["rollouts"] < len(OBJECTIVES) * 8 + 1
    assert set(result["optimum_plans"]) == set(OBJECTIVES) and all(
        len(p) == SPACE.dim for p in result["optimum_plans"].values()
    )
    assert len(result["mined"]["negatives"]) <= 3 and len(result["mined"]["positives"]) <= 3
    assert 0.0 <= result["random_success_share"] <= 1.0


def test_the_objectives_and_the_exploit_ratio_follow_their_definitions():
    success = np.array([False] * 10 + [True] * 3)  # (13,): after reset and each of 12 steps
    rollout = Rollout(success, np.full(12, 2.0, np.float32), np.arange(0, 13, 3), np.array([0.5, 1.0, 1.5, 1.5, 1.5]))
    assert (
        objective_value("critic", rollout) == rollout.critic_return == pytest.approx(0.7)
    )  # mean of score_t - score_0
    assert objective_value("critic+sparse", rollout) == pytest.approx(0.7 + W_SPARSE * 3 / 12)
    assert objective_value("sparse", rollout) == pytest.approx(W_SPARSE * 3 / 12)  # the critic plays no part
    assert objective_value("dense", rollout) == pytest.approx(24.0)
    with pytest.raises(ValueError, match="unknown objective"):
        objective_value("gold", rollout)
    assert exploit(1.05, rollout) == {"exploit_ratio": 1.5, "exploit_below_1": False}
    assert exploit(0.35, rollout) == {"exploit_ratio": 0.5, "exploit_below_1": True}
    rollout.success[:] = False
    assert exploit(0.4, rollout) == {"exploit_ratio": None, "exploit_below_1": None}  # no success to compare
    with pytest.raises(ValueError, match="not scored"):
        _ = Rollout(success, rollout.dense, rollout.frame_steps).critic_return


def test_search_settings_refuse_budgets_outside_the_search():
    with pytest.raises(ValueError, match="budgets"):
        SearchSettings(generations=3, budgets=(4,))


class RecordingPool:
    """Stands in for the rollout pool to record which plans a search asks to have scored: a
    physics-only objective must not ask for the critic (the real pool: the slow tests above)."""

    def __init__(self) -> None:
        self.scored, self.unscored = [], []

    def run(self, jobs):
        out = []
        for job in jobs:
            (self.scored if job.score else self.unscored).append(job.plan.tobytes())
            success = np.array([False, bool(job.plan[0] > 0.9)])  # (2,): one step; rarely a success
            out.append(Rollout(success, np.array([float(job.plan.sum())], np.float32), np.array([0, 1]),
                               np.array([0.0, float(job.plan[1])]) if job.score else None))  # fmt: skip
        return out


def test_the_sparse_search_plays_physics_only_and_starts_from_the_critic_s_first_generation():
    pool = RecordingPool()
    settings = SearchSettings(SPACE, population=4, generations=2, budgets=(2,), seed=0)
    search = PairSearch(pool, TASK, Scene.numbered(TASK, 10_000, 1), settings)
    sparse = search.search("sparse")
    assert not pool.scored and len(pool.unscored) == 8  # no frame sent to a critic while searching
    critic = search.search("critic")
    firsts = [[p.plan.tobytes() for p in gens[0]] for gens in (sparse, critic)]
    assert firsts[0] == firsts[1]  # the same first plans: the two differ only in what guides them after
    assert len(pool.scored) == 8  # the critic's search rescored its first generation, then played its own second


def test_a_round_mines_the_successes_of_every_search_in_turn_and_the_failures_above_the_expert():
    from vlc_trainer.search.search import Played

    def played(x: float, success: bool, critic: float | None, dense: float = 1.0) -> Played:
        rollout = Rollout(np.array([False, success]), np.array([dense], np.float32), np.array([0, 1]),
                          None if critic is None else np.array([0.0, critic]))  # fmt: skip
        return Played(np.array([x, 0.0]), rollout, 0.0)

    expert = played(9.0, True, 0.5).rollout
    searches = {
        "critic": [[played(1.0, False, 0.9), played(2.0, False, 0.2), played(3.0, False, 0.7)]],
        "critic+sparse": [[played(4.0, True, 0.6), played(5.0, True, 0.1)]],
        "dense": [[played(6.0, True, None, dense=3.0), played(7.0, True, None, dense=8.0), played(8.0, False, None)]],
    }
    search = PairSearch(
        RecordingPool(), TASK, Scene.numbered(TASK, 10_000, 0), SearchSettings(SPACE, 2, 1, budgets=(1,))
    )
    mined = search._mined(searches, expert, keep=3)
    assert [p[0] for p in mined["negatives"]] == [1.0, 3.0]  # above the expert's 0.5, highest first
    # in turn: critic+sparse's most under-scored, dense's clearest, then critic+sparse's next (cut at 3)
    assert [p[0] for p in mined["positives"]] == [5.0, 7.0, 4.0]
    assert search._mined(searches, played(9.0, False, 0.5).rollout, keep=3) == {"negatives": [], "positives": []}
    # above a success reached another way: the best scored success found (here 0.05) sets the mark when lower
    success = searches["critic+sparse"][0][1]
    search.memo = {success.plan.tobytes(): success.rollout}
    above = search._mined(searches, expert, keep=3, negatives_above="success")
    assert [p[0] for p in above["negatives"]] == [1.0, 3.0, 2.0] and above["positives"] == mined["positives"]
    with pytest.raises(ValueError, match="expert or success"):
        search._mined(searches, expert, keep=3, negatives_above="dense")
