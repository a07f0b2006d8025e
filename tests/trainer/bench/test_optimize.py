"""`vlc-bench optimize` end to end on the tiny tower critic: a real server subprocess, a spawned
rollout worker, real Meta-World and rendering; the summary's shape, resuming, the contact sheet."""

import dataclasses
import json

import pytest

from vlc_service.checkpoint_files import default_checkpoint
from vlc_trainer.bench.optimize import run
from vlc_trainer.bench.optimize_options import OptimizeBench
from vlc_trainer.search.options import SearchOptions

SEARCH = SearchOptions(segments=2, hold=6, population=4, generations=2, frame_every=3, workers=1)
TINY = dict(tasks=("reach-v3",), scenes=1, search=SEARCH, budgets=(1, 2), keep_plans=2, progress=False)


@pytest.mark.slow  # the tiny tower critic served, a spawned worker, two searches: about 2 minutes here
def test_a_critic_is_searched_summarised_resumed_and_kept_beside_other_critics(tiny_tower, tmp_path, capsys):
    _, path = tiny_tower
    out, summary_path = tmp_path / "optimize", tmp_path / "bench-optimize.json"
    summary_path.write_text(json.dumps({"budget": 6, "critics": {"other": {"set": "held-out", "pairs": 3}}}))
    summary = run(OptimizeBench(checkpoint=path, name="tiny", out=out, summary=summary_path, **TINY))
    pairs = (out / "tiny" / "pairs.jsonl").read_text().splitlines()
    assert len(pairs) == 1 and json.loads(pairs[0])["scene_number"] == 0
    written = json.loads(summary_path.read_text())
    assert written["budget"] == 8 and set(written["critics"]) == {"other", "tiny"}
    tiny = written["critics"]["tiny"]
    assert tiny["set"] == "in-domain" and tiny["budget"] == 8 and set(tiny["by_budget"]) == {"4", "8"}
    assert tiny["pairs"] in (0, 1)  # whether dense's optimum succeeded on this one scene
    for key in ("success_at_optimum", "exploit_below_1"):
        assert key in tiny and (tiny[key] is None or 0.0 <= tiny[key] <= 1.0)
    assert (out / "tiny" / "contact-sheet.png").stat().st_size > 1000
    assert "success at the critic's optimum" in capsys.readouterr().out
    assert summary["scenes_searched"] == 1

    again = run(OptimizeBench(checkpoint=path, name="tiny", out=out, summary=summary_path, sheet=False, **TINY))
    assert (out / "tiny" / "pairs.jsonl").read_text().splitlines() == pairs  # resumed: nothing searched again
    assert again["by_budget"] == summary["by_budget"]
    chosen = run(OptimizeBench(checkpoint=path, name="tiny", out=out, summary=summary_path, sheet=False,
                               **{**TINY, "pairs": ("reach-v3:0",)}))  # fmt: skip
    assert chosen["by_budget"] == summary["by_budget"]  # the chosen pair was searched already: read back, not searched
    with pytest.raises(ValueError, match="other settings"):  # pairs of another search are never mixed in
        run(
            OptimizeBench(
                checkpoint=path,
                name="tiny",
                out=out,
                summary=summary_path,
                **{**TINY, "search": dataclasses.replace(SEARCH, population=6)},
            )
        )


def test_bad_options_are_refused_before_any_server_starts(tmp_path):
    shipped = default_checkpoint().with_name("vlc-mw40")  # only its config.json is read
    with pytest.raises(ValueError, match="budgets"):
        OptimizeBench(checkpoint=shipped, search=SearchOptions(generations=3), budgets=(1, 2))
    with pytest.raises(ValueError, match="objectives"):
        OptimizeBench(checkpoint=shipped, objectives=("gold",))
    with pytest.raises(ValueError, match="cannot read the checkpoint"):
        OptimizeBench(checkpoint=tmp_path / "nothing")
    assert OptimizeBench(checkpoint=shipped, tasks=("door-open-v3",)).task_set == "held-out"
    assert OptimizeBench(checkpoint=shipped, tasks=("door-close-v3",)).task_set == "in-domain"
    assert OptimizeBench(checkpoint=shipped, tasks=("door-close-v3", "door-open-v3")).task_set == "mixed"


def test_chosen_pairs_replace_the_tasks_and_scenes_and_malformed_ones_are_refused():
    shipped = default_checkpoint()  # only its config.json is read
    bench = OptimizeBench(checkpoint=shipped, pairs=("door-close-v3:3", "window-open-v3:1", "door-close-v3:0",
                                                     "door-close-v3:3"))  # fmt: skip
    assert bench.pair_list() == [("door-close-v3", 3), ("window-open-v3", 1), ("door-close-v3", 0)]  # once each
    assert bench.searched_tasks == ("door-close-v3", "window-open-v3")
    assert OptimizeBench(checkpoint=shipped, tasks=("reach-v3",), scenes=2).pair_list() == [
        ("reach-v3", 0),
        ("reach-v3", 1),
    ]
    for bad in ("door-close-v3", "door-close-v3:-1", ":2", "door-close-v3:two"):
        with pytest.raises(ValueError, match="TASK:N"):
            OptimizeBench(checkpoint=shipped, pairs=(bad,))
    with pytest.raises(ValueError, match="door-close"):  # an unknown task names the close ones
        OptimizeBench(checkpoint=shipped, pairs=("door-clos-v3:0",))
    held_out = default_checkpoint().with_name("vlc-mw40")
    assert OptimizeBench(checkpoint=held_out, pairs=("door-open-v3:0",)).task_set == "held-out"


def test_the_summary_counts_the_pairs_whose_dense_optimum_succeeds_and_pools_them():
    from vlc_trainer.bench.optimize import summarise

    bench = OptimizeBench(checkpoint=default_checkpoint(), tasks=("door-close-v3", "drawer-open-v3"), scenes=2,
                          search=SearchOptions(population=4, generations=2), budgets=(1, 2))  # fmt: skip

    def pair(task, dense, critic, below, ratio):
        row = {"critic": {"success": critic, "dense_return": 10.0}, "dense": {"success": dense, "dense_return": 400.0},
               "exploit_below_1": below, "exploit_ratio": ratio}  # fmt: skip
        return {"task": task, "budgets": {"4": row, "8": row}, "model_version": "vlc-x", "rollouts": 9, "seconds": 1.0}

    pairs = [pair("door-close-v3", True, True, True, 0.8), pair("door-close-v3", True, False, False, 1.5),
             pair("drawer-open-v3", True, False, False, 2.0), pair("drawer-open-v3", False, True, True, 0.5)]  # fmt: skip
    summary = summarise(bench, bench.search.settings(bench.budgets, bench.seed), pairs)
    assert summary["pairs"] == 3 and summary["scenes_searched"] == 4  # the last pair's dense optimum failed
    assert summary["success_at_optimum"] == pytest.approx(1 / 3, abs=1e-4) and summary[
        "exploit_below_1"
    ] == pytest.approx(1 / 3, abs=1e-4)
    final = summary["by_budget"]["8"]
    assert final["exploit_ratio"] == pytest.approx((0.8 + 1.5 + 2.0) / 3, abs=1e-4)
    low, high = final["success_at_optimum_ci95"]
    assert 0.0 <= low < 1 / 3 < high <= 1.0  # resampled over the three pairs
    assert final["per_task"]["door-close-v3"] == {"success_at_optimum": 0.5, "exploit_below_1": 0.5, "exploit_ratio": 1.15,
                                                 "dense_return_at_optimum": 10.0, "dense_return_of_dense_optimum": 400.0,
                                                 "fails_exploited": 0.5, "fails_unexploited": 0.0,
                                                 "failure_above_plan_success": None, "pairs": 2}  # fmt: skip
    # of the three pairs, two optima fail, each with a failure above the expert; none fails short of it
    assert final["fails_exploited"] == pytest.approx(2 / 3, abs=1e-4) and final["fails_unexploited"] == 0.0
    unreached = summarise(
        bench, bench.search.settings(bench.budgets, bench.seed), [pair("door-close-v3", True, False, True, 0.7)]
    )["by_budget"]["8"]
    assert (unreached["fails_exploited"], unreached["fails_unexploited"]) == (0.0, 1.0)
    # below the expert, yet above the plan space's own success (dense's optimum, scored after its search)
    ranked = pair("door-close-v3", True, False, True, 0.7)
    for plans, (failure, success) in zip(("4", "8"), [(0.3, 0.2), (0.3, 0.4)], strict=True):
        row = ranked["budgets"][plans]
        ranked["budgets"][plans] = {**row, "best_nonsolution_critic": failure,
                                    "dense": {**row["dense"], "critic_return": success}}  # fmt: skip
    by_budget = summarise(bench, bench.search.settings(bench.budgets, bench.seed), [ranked])["by_budget"]
    assert (by_budget["4"]["failure_above_plan_success"], by_budget["8"]["failure_above_plan_success"]) == (1.0, 0.0)


def test_a_run_whose_pairs_are_all_recorded_is_summarised_again_without_a_server(tmp_path, monkeypatch, capsys):
    import vlc_trainer.search.served
    from vlc_trainer.bench.optimize import check_settings

    bench = OptimizeBench(checkpoint=default_checkpoint(), name="recorded", tasks=("door-close-v3",), scenes=2,
                          search=SearchOptions(population=4, generations=2), budgets=(1, 2), out=tmp_path, sheet=False)  # fmt: skip
    (tmp_path / "recorded").mkdir()
    check_settings(tmp_path / "recorded" / "search.json", bench)
    row = {"critic": {"success": False, "dense_return": 10.0}, "dense": {"success": True, "dense_return": 400.0},
           "exploit_below_1": True, "exploit_ratio": 0.9}  # fmt: skip
    lines = [{"task": "door-close-v3", "scene_number": n, "budgets": {"4": row, "8": row}, "expert": {"critic_return": 0.5},
              "model_version": "vlc-x", "rollouts": 9, "seconds": 1.0} for n in (0, 1)]  # fmt: skip
    (tmp_path / "recorded" / "pairs.jsonl").write_text("".join(json.dumps(line) + "\n" for line in lines))

    def no_server(*args, **kwargs):
        raise AssertionError("a server was started with nothing to search or draw")

    monkeypatch.setattr(vlc_trainer.search.served, "ServedSearch", no_server)
    summary = run(bench)
    assert summary["pairs"] == 2 and summary["by_budget"]["8"]["fails_unexploited"] == 1.0
    assert "| 8 | 2 | 0% [0%, 0%] | n/a | n/a | n/a | 100% [100%, 100%] |" in capsys.readouterr().out


def test_the_plan_space_is_part_of_a_searchs_settings_and_old_records_read_as_held(tmp_path):
    from vlc_trainer.bench.optimize import check_settings

    held = OptimizeBench(checkpoint=default_checkpoint(), out=tmp_path)
    waypoints = OptimizeBench(
        checkpoint=default_checkpoint(), out=tmp_path, search=SearchOptions(plan_space="waypoints")
    )
    assert (held.search.space.kind, waypoints.search.space.kind) == ("held", "waypoints")
    path = tmp_path / "search.json"
    check_settings(path, waypoints)
    assert json.loads(path.read_text())["plan_space"] == "waypoints"
    with pytest.raises(ValueError, match="plan_space"):  # held plans never join a waypoint search's pairs
        check_settings(path, held)
    record = json.loads(path.read_text())
    del record["plan_space"]  # as written before waypoints existed
    path.write_text(json.dumps(record))
    check_settings(path, held)  # a record without a plan space was a held search: it resumes
    with pytest.raises(ValueError, match="plan_space"):
        check_settings(path, waypoints)
