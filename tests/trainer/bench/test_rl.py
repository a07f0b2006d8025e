"""`vlc-bench rl` hands its SAC settings to every vlc-actor it starts, as vlc-actor parses them."""

import dataclasses
import json
import pathlib

import pytest
import tyro

from vlc_client.actor.cli import Args
from vlc_client.actor.sac import SACConfig
from vlc_client.entrypoint import flags_of
from vlc_trainer.bench.rl import RLBench, actor_command


def parsed(bench: RLBench, reward: str = "dense") -> Args:
    argv = actor_command(bench, "reach-v3", reward, 1, "tcp/127.0.0.1:7447")
    assert argv[1:3] == ["-m", "vlc_client.actor.cli"]
    return tyro.cli(Args, args=argv[3:])


def test_the_default_sac_adds_no_flags_and_the_actor_gets_the_default():
    bench = RLBench(checkpoint=pathlib.Path("models/vlc-mw50"))
    assert flags_of(bench.sac, "sac") == []
    assert parsed(bench).sac == SACConfig()
    assert parsed(bench).bus.connect == () and parsed(bench, reward="sparse").bus.connect == ()  # no server to join


def test_changed_sac_fields_reach_the_actor():
    sac = SACConfig(hidden=(256, 256), bf16=True, update_every=2, autotune=False, q_lr=5e-4)
    bench = RLBench(checkpoint=pathlib.Path("models/vlc-mw50"), sac=sac, device="cuda", w_vlc=10.0,
                    vlc_after_success="hold")  # fmt: skip
    args = parsed(bench, reward="vlc")
    assert args.sac == sac and args.reward == "vlc" and args.seed == 1 and args.device == "cuda"
    assert args.vlc_after_success == "hold" and parsed(RLBench(), reward="vlc").vlc_after_success == "score"
    assert args.w_vlc == 10.0 and args.bus.connect == ("tcp/127.0.0.1:7447",) and args.namespace == "bench-rl"
    assert (args.total_steps, args.eval_every, args.threads) == (bench.steps, bench.eval_every, 1)


def write_curve(out: pathlib.Path, run: str, rates: list[float], every: int = 1000) -> None:
    (out / run).mkdir(parents=True)
    lines = [f'{{"step": {every * (i + 1)}, "eval_success_rate": {r}}}' for i, r in enumerate(rates)]
    (out / run / "metrics.jsonl").write_text("\n".join(lines) + "\n")


def test_the_report_gives_intervals_steps_to_sparse_final_and_the_offline_alignment(tmp_path, capsys):
    import json

    from vlc_trainer.bench.rl import report

    critic = tmp_path / "critic"
    critic.mkdir()
    (critic / "eval-mw10.json").write_text(json.dumps({"per_task": {"reach-v3": {"reward_alignment": 0.55}}}))
    out = tmp_path / "rl"
    for seed, (vlc, sparse) in enumerate([([0.2, 0.6, 0.8], [0.0, 0.2, 0.4]), ([0.4, 0.8, 1.0], [0.0, 0.0, 0.2]),
                                          ([0.0, 0.4, 0.6], [0.0, 0.2, 0.3])]):  # fmt: skip
        write_curve(out, f"reach-v3-vlc-{seed}", vlc)
        write_curve(out, f"reach-v3-sparse-{seed}", sparse)
    bench = RLBench(tasks=("reach-v3",), rewards=("vlc", "sparse"), seeds=3, steps=3000, checkpoint=critic,
                    out=out, report_only=True, summary_out=tmp_path / "docs" / "bench-rl.json")  # fmt: skip
    summary = report(bench, failed=[], wall_s=None)["summary"]
    row = summary["tasks"]["reach-v3"]
    assert row["alignment"] == 0.55 and row["critic"] == "critic" and row["sparse_final"] == 0.3
    vlc = row["rewards"]["vlc"]
    assert vlc["final"] == 0.8 and vlc["seeds"] == 3 and vlc["best"] == 0.8
    low, high = vlc["final_ci95"]
    assert 0.3 < low < 0.8 < high == 1.0  # t-interval over 3 seeds (sd 0.2: 0.8 ± 0.50), clipped at 1
    assert vlc["steps_to_sparse_final"] == 2000  # its mean curve: 0.2, 0.6, 0.8 against sparse's final 0.3
    assert row["rewards"]["sparse"]["steps_to_sparse_final"] == 3000
    assert vlc["steps_to_half"] == 2000 and row["rewards"]["sparse"]["steps_to_half"] is None
    assert vlc["first_success_steps"] == [1000, 1000, 2000] and row["rewards"]["sparse"]["first_success_steps"] == [
        2000, 3000, 2000]  # fmt: skip
    assert vlc["steps_to_half_seeds"] == [2000, 2000, 3000] and row["rewards"]["sparse"]["steps_to_half_seeds"] == [
        None] * 3  # fmt: skip
    # VLC's interval [0.30, 1.0] overlaps sparse's (0.3 ± 0.25); sparse's mean curve reaches 0.3 at 3000, VLC's at 2000.
    assert row["targets"] == {"vlc_above_sparse": False, "speedup_to_sparse_final": 1.5}
    assert summary["sac"] == "float32" and summary["sac_hidden"] == [400, 400, 400]  # the width is named
    assert summary["vlc_after_success"] == "score"  # and how the VLC runs' critic term was taken
    assert json.loads((tmp_path / "docs" / "bench-rl.json").read_text()) == summary
    out = capsys.readouterr().out
    assert "## SAC (400 x 400 x 400, float32)" in out
    assert "| reach-v3 (critic, 0.55) | 80% [30%, 100%] / 80% / 2000 / 2000 / 1000 (3) |" in out
    assert (
        "reach-v3: VLC + sparse's final interval above sparse's: no; sparse's steps to its final / VLC + sparse's: 1.5 x"
        in out
    )
    assert "each seed's steps to 50%: vlc 2000, 2000, 3000; sparse -, -, -" in out


def test_a_recorded_run_counts_as_finished_when_its_run_directory_is_gone(tmp_path):
    from vlc_trainer.bench.rl import finished, report

    out, record = tmp_path / "rl", tmp_path / "docs" / "rl-runs"
    write_curve(out, "reach-v3-sparse-0", [0.0, 0.5])
    (out / "reach-v3-sparse-0" / "policy.json").write_text(json.dumps({"profile": {"steps_per_s": 9.5}}))
    (out / "reach-v3-sparse-0" / "policy.safetensors").write_bytes(b"weights")
    bench = RLBench(tasks=("reach-v3",), rewards=("sparse",), seeds=1, steps=2000, out=out, record=record)
    report(dataclasses.replace(bench, report_only=True), failed=[], wall_s=None)  # records what finished before
    assert sorted(p.name for p in (record / "reach-v3-sparse-0").iterdir()) == ["metrics.jsonl", "policy.json"]
    import shutil

    shutil.rmtree(out)  # the machine that ran it is gone; the record was committed
    assert finished(bench, "reach-v3", "sparse", 0)  # --resume would keep it
    results = report(bench, failed=[], wall_s=None)
    assert results["runs"]["reach-v3/sparse"] == [[(1000, 0.0), (2000, 0.5)]]
    assert results["profiles"] == {"reach-v3-sparse-0": {"steps_per_s": 9.5}}
    assert not finished(dataclasses.replace(bench, record=None), "reach-v3", "sparse", 0)


def test_the_planner_s_figures_of_each_task_go_beside_it(tmp_path, capsys):
    from vlc_trainer.bench.rl import report

    def optimized(per_task):
        return {"budget": 80, "by_budget": {"80": {"per_task": per_task}}}

    found = tmp_path / "bench-optimize.json"
    found.write_text(json.dumps({"critics": {
        "ours": optimized({"reach-v3": {"success_at_optimum": 0.25, "critic+sparse_success": 0.75, "pairs": 4}}),
        "sparse": optimized({"reach-v3": {"sparse_success": 0.5, "success_at_optimum": None, "pairs": 4}})}}))  # fmt: skip
    out = tmp_path / "rl"
    write_curve(out, "reach-v3-sparse-0", [0.0, 0.5])
    bench = RLBench(tasks=("reach-v3",), rewards=("sparse",), seeds=1, steps=2000, out=out, report_only=True,
                    optimum=("ours", "sparse"), optimum_from=found)  # fmt: skip
    row = report(bench, failed=[], wall_s=None)["summary"]["tasks"]["reach-v3"]["optimum"]
    assert {k: row[k] for k in ("success_at_optimum", "critic+sparse_success", "sparse_success", "pairs")} == {
        "success_at_optimum": 0.25, "critic+sparse_success": 0.75, "sparse_success": 0.5, "pairs": 4}  # fmt: skip
    assert row["from"]["sparse_success"] == "sparse at 80 plans"
    assert "| 25% / 75% / 50% (4) |" in capsys.readouterr().out
    with pytest.raises(ValueError, match=r"--optimum \['gone'\] are not in"):
        report(dataclasses.replace(bench, optimum=("gone",)), failed=[], wall_s=None)


def test_report_only_keeps_what_the_runs_recorded_and_rereads_only_their_metrics(tmp_path):
    from vlc_trainer.bench.rl import run

    out = tmp_path / "rl"
    write_curve(out, "reach-v3-sparse-0", [0.0, 0.5])
    recorded = {"config": {"steps": 2000, "sac": {"hidden": [256, 256]}}, "servers_cpu_s": [12.5],
                "loops_cpu_s": {"reach-v3/vlc-loop/0": [3.0, 4.0]}, "wall_s": 99, "failed": [["reach-v3", "dense", 0]]}  # fmt: skip
    (out / "results.json").write_text(json.dumps({**recorded, "summary": {"stale": True}}))
    bench = RLBench(tasks=("reach-v3",), rewards=("sparse",), seeds=1, steps=2000, out=out, report_only=True,
                    summary_out=tmp_path / "bench-rl.json")  # fmt: skip
    results = run(bench)
    written = json.loads((out / "results.json").read_text())
    for key, value in recorded.items():  # the flags of this call are not the runs' settings
        assert results[key] == value and written[key] == value, key
    assert written["summary"]["tasks"]["reach-v3"]["rewards"]["sparse"]["final"] == 0.5  # from the metrics


def test_first_seed_adds_seeds_to_an_earlier_comparison(tmp_path):
    """--first-seed 1 --seeds 2 reports seeds 1 and 2 only (the runs of seed 0 are another report's)."""
    from vlc_trainer.bench.rl import report

    out = tmp_path / "rl"
    for seed, curve in enumerate([[0.0, 0.0, 0.0], [0.2, 0.4, 0.6], [0.2, 0.6, 1.0]]):
        write_curve(out, f"reach-v3-sparse-{seed}", curve)
    bench = RLBench(tasks=("reach-v3",), rewards=("sparse",), seeds=2, first_seed=1, steps=3000, out=out,
                    report_only=True)  # fmt: skip
    assert bench.seed_range == range(1, 3)
    row = report(bench, failed=[], wall_s=None)["summary"]["tasks"]["reach-v3"]["rewards"]["sparse"]
    assert row["seeds"] == 2 and row["final"] == pytest.approx(0.8)
    with pytest.raises(ValueError, match="--first-seed >= 0"):
        RLBench(first_seed=-1)


def test_the_camera_thread_reaches_the_vlc_actors_and_before_turns_it_off():
    from vlc_trainer.bench.options import RLSpeedBench
    from vlc_trainer.bench.rl_speed import rl_bench

    assert parsed(RLBench(checkpoint=pathlib.Path("models/vlc-mw50")), reward="vlc").camera_thread
    config = RLSpeedBench(checkpoint=pathlib.Path("models/vlc-mw50"), out=pathlib.Path("/tmp/speed"))
    before, after = rl_bench(config, "before", 2, 0), rl_bench(config, "after", 1, 0)
    assert not parsed(before, reward="vlc").camera_thread and parsed(after, reward="vlc").camera_thread
    assert (before.seeds, before.parallel, before.rewards, before.tasks) == (2, 2, ("vlc",), ("door-close-v3",))
    assert before.out != after.out and not before.resume  # every case runs afresh, in a directory of its own
    # Every other setting is the same for both.
    differs = {f for f in RLBench.__dataclass_fields__ if getattr(before, f) != getattr(after, f)}
    assert differs == {"camera_thread", "seeds", "parallel", "out"}


def test_two_runs_rate_is_all_their_steps_over_the_longest_loop():
    from vlc_trainer.bench.rl_speed import summed_rate

    profiles = {"a": {"steps": 3000, "wall_s": 100.0}, "b": {"steps": 3000, "wall_s": 150.0}}
    assert summed_rate(profiles) == 40.0
    assert summed_rate({"a": {"steps": 300, "wall_s": 30.0}}) == 10.0


def test_rl_speed_refuses_a_budget_without_updates():
    from vlc_trainer.bench import rl_speed
    from vlc_trainer.bench.options import RLSpeedBench
    from vlc_trainer.bench.rl_protocol import RLProtocol

    with pytest.raises(ValueError, match="learning-starts"):
        RLSpeedBench(protocol=RLProtocol(steps=100, learning_starts=100))
    # its runs' budget is vlc-bench rl's protocol, set by the same flags as there
    config = tyro.cli(RLSpeedBench, args=["--steps", "800", "--learning-starts", "80", "--eval-episodes", "2"])
    assert config.protocol == RLProtocol(steps=800, learning_starts=80, eval_every=1500, eval_episodes=2)
    run = rl_speed.rl_bench(config, "after", 1, 0)
    assert (run.steps, run.learning_starts, run.eval_every, run.eval_episodes) == (800, 80, 1500, 2)


@pytest.mark.slow
def test_rl_speed_runs_real_actors_both_ways_and_writes_the_four_rates(tmp_path):
    import json
    import subprocess
    import sys

    summary = tmp_path / "docs" / "bench-rl-speed.json"
    run = subprocess.run(
        [sys.executable, "-m", "vlc_trainer.bench.cli", "rl-speed", "--steps", "80", "--learning-starts", "40",
         "--eval-every", "40", "--eval-episodes", "1", "--episode-steps", "40", "--sac.hidden", "32", "32",
         "--sac.batch-size", "32", "--out", str(tmp_path / "speed"), "--json-out", str(summary)],
        capture_output=True, text=True, timeout=400,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    rates = json.loads(summary.read_text())
    assert set(rates) == {"one_run", "two_runs"} and all(set(r) == {"before", "after"} for r in rates.values())
    assert all(v > 0 for r in rates.values() for v in r.values())
    report = json.loads((tmp_path / "speed" / "report.json").read_text())
    after_one = report["cases"]["1"]["after"][0]["profiles"]
    assert (
        list(after_one) == ["door-close-v3-vlc-0"] and after_one["door-close-v3-vlc-0"]["camera_thread"]["frames"] > 80
    )
    assert "camera_thread" not in report["cases"]["2"]["before"][0]["profiles"]["door-close-v3-vlc-1"]
    assert "Where a step's time goes" in run.stdout


def test_rl_speed_keeps_the_repeats_it_has_and_refuses_a_report_of_other_settings(tmp_path, monkeypatch):
    from vlc_trainer.bench import rl_speed
    from vlc_trainer.bench.options import RLSpeedBench
    from vlc_trainer.bench.rl_protocol import RLProtocol

    config = RLSpeedBench(checkpoint=pathlib.Path("models/vlc-mw50"), out=tmp_path, runs=(1,), repeats=2)
    done = {"steps_per_s": 10.0, "profiles": {}, "server_cpu_ms_per_step": 5.0}
    rl_speed.write_report(config, {"1": {"before": [done], "after": [done]}})
    measured = []
    monkeypatch.setattr(
        rl_speed, "measure", lambda c, s, r, rep: measured.append((s, rep)) or {**done, "steps_per_s": 20.0}
    )
    monkeypatch.setattr(rl_speed, "print_tables", lambda *a: None)
    report = rl_speed.run(config)
    assert measured == [("before", 1), ("after", 1)]  # only the second repeat of each
    assert report["medians"] == {"1": {"before": 15.0, "after": 15.0}}
    with pytest.raises(ValueError, match="other settings"):
        rl_speed.kept_cases(
            RLSpeedBench(checkpoint=pathlib.Path("models/vlc-mw50"), out=tmp_path, protocol=RLProtocol(steps=6000))
        )


def test_rl_speed_report_only_without_a_report_is_a_clear_error(tmp_path):
    from vlc_trainer.bench import rl_speed
    from vlc_trainer.bench.options import RLSpeedBench

    with pytest.raises(ValueError, match="no .*report.json to report from"):
        rl_speed.run(RLSpeedBench(checkpoint=pathlib.Path("models/vlc-mw50"), out=tmp_path, report_only=True))


def test_a_vlc_loop_run_is_a_vlc_actor_on_its_own_loop_and_its_vlc_loop_parses(tmp_path):
    from vlc_trainer.bench.options import LoopBench
    from vlc_trainer.bench.rl_loop import loop_command, namespace_of
    from vlc_trainer.loop_cli import Args as LoopArgs

    loop = LoopBench(data=(tmp_path / "offline",), episodes_per_round=5, lr=3e-4, anchor=0.5)  # anchor: a round setting
    bench = RLBench(checkpoint=pathlib.Path("models/vlc-mw50"), rewards=("vlc-loop",), loop=loop, out=tmp_path)
    args = parsed(bench, reward="vlc-loop")
    assert args.reward == "vlc" and args.namespace == namespace_of("reach-v3", 1)
    argv = actor_command(bench, "reach-v3", "vlc-loop", 1, "tcp/127.0.0.1:7000")
    assert argv[argv.index("--namespace") + 1] == namespace_of("reach-v3", 1) != namespace_of("reach-v3", 2)
    command = loop_command(bench, "reach-v3", 1, "tcp/127.0.0.1:7000")
    assert command[1:3] == ["-m", "vlc_trainer.loop_cli"]
    parsed_loop = tyro.cli(LoopArgs, args=command[3:])
    assert parsed_loop.data == loop.data and parsed_loop.episodes_per_round == 5 and parsed_loop.lr == 3e-4
    assert parsed_loop.anchor == 0.5
    for field in dataclasses.fields(LoopBench):  # every bench field reaches vlc-loop, at its default too
        assert getattr(parsed_loop, field.name) == getattr(loop, field.name), field.name
    assert parsed_loop.namespace == namespace_of("reach-v3", 1) and parsed_loop.bus.connect == ("tcp/127.0.0.1:7000",)
    assert parsed_loop.out == tmp_path / "reach-v3-vlc-loop-1" / "loop" and parsed_loop.tasks.count(",") == 49
    with pytest.raises(ValueError, match="loop.data"):
        RLBench(checkpoint=pathlib.Path("models/vlc-mw50"), rewards=("vlc-loop",))


def test_a_loop_runs_rounds_are_summarised_from_its_rounds_log(tmp_path):
    from vlc_trainer.bench.rl_loop import round_summary

    run = tmp_path / "door-close-v3-vlc-loop-0"
    assert round_summary(run) is None  # no rounds yet
    (run / "loop").mkdir(parents=True)
    rounds = [{"round": 0, "val_r1": 0.9},
              {"round": 1, "new_episodes": 10, "new_successes": 0, "served_failure_return_new": 0.2,
               "served_ranking_new": None, "val_r1": 0.9, "gate_passed": True, "version": "v1", "relabelled_episodes": 10,
               "train_s": 300.0},
              {"round": 2, "new_episodes": 10, "new_successes": 2, "served_failure_return_new": -0.1,
               "served_ranking_new": 0.75, "val_r1": 0.8, "gate_passed": False, "version": None, "train_s": 400.0}]  # fmt: skip
    (run / "loop" / "rounds.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rounds))
    s = round_summary(run)
    assert (s["rounds"], s["published"], s["gate_refused"], s["episodes"], s["new_successes"]) == (2, 1, 1, 20, 2)
    assert (s["served_failure_return_first"], s["served_failure_return_last"], s["served_ranking_last"]) == (
        0.2,
        -0.1,
        0.75,
    )
    assert (s["val_r1_min"], s["reference_val_r1"], s["relabelled_episodes"], s["train_s_median"]) == (
        0.8,
        0.9,
        10,
        350.0,
    )


def test_a_stopped_run_with_a_checkpoint_goes_on_and_one_without_starts_over(tmp_path):
    from vlc_client.actor.checkpoint import FILE
    from vlc_trainer.bench.rl import actor_command, resumable

    bench = RLBench(tasks=("reach-v3",), rewards=("sparse", "dense"), seeds=1, steps=2000, out=tmp_path / "rl")
    write_curve(bench.out, "reach-v3-sparse-0", [0.0])  # stopped halfway, after its checkpoint
    (bench.run_dir("reach-v3", "sparse", 0) / FILE).write_bytes(b"state")
    write_curve(bench.out, "reach-v3-dense-0", [0.0])  # stopped before its first checkpoint
    assert resumable(bench, "reach-v3", "sparse", 0) and not resumable(bench, "reach-v3", "dense", 0)
    assert not resumable(bench, "reach-v3", "vlc-loop", 0)  # the loop's own state is not checkpointed
    assert "--resume" in actor_command(bench, "reach-v3", "sparse", 0, "", resume=True)
    assert "--resume" not in actor_command(bench, "reach-v3", "dense", 0, "")
