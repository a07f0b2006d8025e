"""`vlc-bench datagen` runs end to end on a tiny workload (what it prints, not how fast)."""

import json
import pathlib
import signal
import subprocess
import sys
import time

import pytest


@pytest.mark.slow
def test_datagen_bench_prints_its_table(tmp_path):
    exe = pathlib.Path(sys.executable).with_name("vlc-bench")
    argv = ["datagen", "--tasks", "reach-v3", "--successes", "1", "--failures", "1", "--workers", "1",
            "--repeats", "1", "--resolution", "24", "--no-project", "--json-out", str(tmp_path / "b.json")]  # fmt: skip
    done = subprocess.run([str(exe), *argv], capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr
    assert "| workers | episodes | frames |" in done.stdout and "render_ms_96px_fast" in done.stdout
    assert "render_ms_96px_msaa0" in done.stdout and "multisampling off (--multisample 0), 1 workers" in done.stdout
    results = json.loads((tmp_path / "b.json").read_text())
    assert results["throughput"][0]["episodes"] == 2 and results["throughput"][0]["frames_per_s"] > 0
    off = results["throughput_msaa_off"]
    assert off["multisample"] == 0 and off["episodes"] == 2 and results["msaa_off_speedup"] > 0


@pytest.mark.slow
def test_train_bench_prints_clips_per_second():
    exe = pathlib.Path(sys.executable).with_name("vlc-bench")
    argv = [
        "train",
        "--captions-per-batch",
        "2",
        "--failures-per-batch",
        "1",
        "--threads",
        "1",
        "--steps",
        "1",
        "--repeats",
        "1",
    ]
    done = subprocess.run([str(exe), *argv], capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr
    assert "| image encoder | trained parameters | torch threads | clips/s | steps/s |" in done.stdout
    rows = [
        line.split("|") for line in done.stdout.splitlines() if line.startswith(("| cnn |", "| efficientnet-lite0 |"))
    ]
    assert [r[1].strip() for r in rows] == ["cnn", "efficientnet-lite0"]  # the second on cached tower features
    assert all(float(r[4]) > 0 and int(r[2].replace(",", "")) > 0 for r in rows)  # clips/s, trained parameters


@pytest.mark.slow
def test_tower_bench_times_each_tower_against_the_first(tmp_path, clip_dirs):
    exe = pathlib.Path(sys.executable).with_name("vlc-bench")
    argv = ["tower", "--towers", "efficientnet-lite0", str(clip_dirs["open_clip"]), "--batch-sizes", "1", "3",
            "--threads", "1", "--repeats", "1", "--frame-size", "32", "--json-out", str(tmp_path / "t.json")]  # fmt: skip
    done = subprocess.run([str(exe), *argv], capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr
    assert "| tower | GFLOPs / frame | torch threads | batch | ms / frame |" in done.stdout
    results = json.loads((tmp_path / "t.json").read_text())
    assert [(r["tower"].split("/")[-1], r["batch"]) for r in results["rows"]] == [
        ("efficientnet-lite0", 1), ("efficientnet-lite0", 3), ("open_clip", 1), ("open_clip", 3)]  # fmt: skip
    assert all(r["ms_per_frame"] > 0 and r["gflops_per_frame"] > 0 for r in results["rows"])
    assert [r["x_first"] for r in results["rows"][:2]] == [1.0, 1.0]
    assert results["text"][0]["ms_per_caption"] > 0  # the CLIP's text tower, uncached


@pytest.mark.slow
def test_serve_bench_runs_a_real_server_and_prints_its_table(tmp_path):
    import torch

    from vlc_service import checkpoint
    from vlc_service.model import Critic, ModelConfig

    torch.manual_seed(0)
    checkpoint.save(tmp_path / "tiny", Critic(ModelConfig.tiny()), extra={"render": {"width": 32, "height": 32}})
    exe = pathlib.Path(sys.executable).with_name("vlc-bench")
    argv = ["serve", "--checkpoint", str(tmp_path / "tiny"), "--actors", "1", "2", "--steps", "5", "--repeats", "1",
            "--long-steps", "30", "--memory-episodes", "3", "--memory-steps", "4", "--rerun-actors", "2",
            "--json-out", str(tmp_path / "serve.json")]  # fmt: skip
    done = subprocess.run([str(exe), *argv], capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr
    assert "| actors | bus p50 / p99 ms |" in done.stdout and "KB per episode" in done.stdout
    results = json.loads((tmp_path / "serve.json").read_text())
    assert [r["actors"] for r in results["rows"]] == [1, 2]
    assert all(r["bus_steps_per_s"] > 0 and r["floor_p50_ms"] > 0 for r in results["rows"])
    rerun = results["rerun"]  # the live view's cost: a fresh server per --rerun mode
    assert set(rerun["steps_per_s"]) == {"off", "save", "serve"} and set(rerun["cost_vs_off_pct"]) == {"save", "serve"}
    assert all(v > 0 for v in rerun["server_cpu_ms_per_step"].values())  # the server did work in every mode
    assert set(rerun["cpu_cost_vs_off_pct"]) == {"save", "serve"}
    assert "Rerun view, 2 actors closed loop" in done.stdout and "Server CPU ms per step" in done.stdout
    # The same with the actors in processes of their own.
    argv = argv[:-2] + ["--actor-processes", "2", "--rerun-modes", "--json-out", str(tmp_path / "procs.json")]
    done = subprocess.run([str(exe), *argv], capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr
    results = json.loads((tmp_path / "procs.json").read_text())
    assert results["actor_processes"] == 2 and all(r["bus_steps_per_s"] > 0 for r in results["rows"])
    assert "actors in 2 processes" in done.stdout and "rerun" not in results


@pytest.mark.slow
def test_actor_bench_runs_the_three_modes_against_a_real_server(tmp_path):
    import torch

    from vlc_service import checkpoint
    from vlc_service.model import Critic, ModelConfig

    torch.manual_seed(0)
    render = {"camera": "corner", "width": 32, "height": 32}
    checkpoint.save(tmp_path / "tiny", Critic(ModelConfig.tiny()), extra={"render": render})
    exe = pathlib.Path(sys.executable).with_name("vlc-bench")
    argv = ["actor", "--checkpoint", str(tmp_path / "tiny"), "--task", "reach-v3", "--steps", "20",
            "--episode-steps", "10", "--pipeline", "4", "--repeats", "1", "--vec-envs", "1", "2",
            "--json-out", str(tmp_path / "a.json")]  # fmt: skip
    done = subprocess.run([str(exe), *argv], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "| reward | env steps/s |" in done.stdout and "vlc, pipelined (4)" in done.stdout
    results = json.loads((tmp_path / "a.json").read_text())
    assert [r["mode"] for r in results["rows"]] == ["sparse", "vlc, blocking", "vlc, pipelined (4)"]
    assert results["render_ms"] > 0 and results["sac_update_ms"] > 0
    assert [r["envs"] for r in results["vec_rows"]] == [1, 2] and "| gymnasium.make_vec" in done.stdout
    assert all(r["steps_per_s"] > 0 and r["physics_steps_per_s"] > 0 for r in results["vec_rows"])


@pytest.mark.slow
def test_rl_bench_runs_real_actors_and_plots_their_curves(tmp_path):
    import torch

    from vlc_service import checkpoint
    from vlc_service.model import Critic, ModelConfig

    torch.manual_seed(0)
    render = {"camera": "corner", "width": 32, "height": 32}
    checkpoint.save(tmp_path / "tiny", Critic(ModelConfig.tiny()), extra={"render": render})
    exe = pathlib.Path(sys.executable).with_name("vlc-bench")
    # reach-v3 held out: its VLC reward comes from the server of --held-out-checkpoint, in its own namespace.
    argv = ["rl", "--held-out-checkpoint", str(tmp_path / "tiny"), "--held-out-tasks", "reach-v3", "--tasks", "reach-v3",
            "--rewards", "vlc", "sparse", "--seeds", "1", "--steps", "60", "--episode-steps", "20",
            "--learning-starts", "30", "--eval-every", "30", "--eval-episodes", "1", "--sac.bf16",
            "--out", str(tmp_path / "rl")]  # fmt: skip
    done = subprocess.run([str(exe), *argv], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "| task (critic, offline alignment) | vlc | sparse |" in done.stdout and "failed runs: none" in done.stdout
    assert "| reach-v3 (tiny, n/a) |" in done.stdout
    results = json.loads((tmp_path / "rl" / "results.json").read_text())
    assert [s for s, _ in results["runs"]["reach-v3/vlc"][0]] == [30, 60]
    assert (tmp_path / "rl" / "curves.png").stat().st_size > 0
    # --report-only rebuilds the report from what is on disk; an unfinished run is left out, and named.
    metrics = tmp_path / "rl" / "reach-v3-sparse-0" / "metrics.jsonl"
    metrics.write_text("".join(line + "\n" for line in metrics.read_text().splitlines() if '"step": 60' not in line))
    again = subprocess.run([str(exe), *argv, "--report-only"], capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    assert "unfinished (left out): reach-v3/sparse/0 (to step 30)" in again.stdout
    results = json.loads((tmp_path / "rl" / "results.json").read_text())
    assert results["runs"]["reach-v3/sparse"] == [] and len(results["runs"]["reach-v3/vlc"]) == 1
    # Rerun the bench: the finished vlc run is kept, the cut sparse one starts over and finishes.
    resumed = subprocess.run([str(exe), *argv], capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert "kept 1 finished run(s)" in resumed.stdout and "started reach-v3 / sparse / seed 0" in resumed.stdout
    results = json.loads((tmp_path / "rl" / "results.json").read_text())
    assert [s for s, _ in results["runs"]["reach-v3/sparse"][0]] == [30, 60] and not results["unfinished"]


@pytest.mark.slow
def test_rl_bench_stopped_with_sigterm_stops_its_actors_and_lets_them_save(tmp_path):
    exe = pathlib.Path(sys.executable).with_name("vlc-bench")
    argv = ["rl", "--tasks", "reach-v3", "--rewards", "sparse", "--seeds", "1", "--steps", "100000",
            "--episode-steps", "20", "--learning-starts", "50000", "--eval-every", "20", "--eval-episodes", "1",
            "--out", str(tmp_path / "rl")]  # fmt: skip
    bench = subprocess.Popen([str(exe), *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    metrics = tmp_path / "rl" / "reach-v3-sparse-0" / "metrics.jsonl"
    try:
        deadline = time.monotonic() + 120
        while not (metrics.exists() and "eval_success_rate" in metrics.read_text()):  # stepping, evaluated once
            assert time.monotonic() < deadline and bench.poll() is None
            time.sleep(0.2)
        bench.send_signal(signal.SIGTERM)
        out, err = bench.communicate(timeout=60)
    finally:
        bench.kill()
    assert bench.returncode == 130 and "stopped reach-v3 / sparse / seed 0" in out, err
    assert json.loads((tmp_path / "rl" / "reach-v3-sparse-0" / "policy.json").read_text())["steps"] >= 20
    results = json.loads((tmp_path / "rl" / "results.json").read_text())  # still reported, the run listed apart
    assert [u["run"] for u in results["unfinished"]] == ["reach-v3/sparse/0"] and results["runs"][
        "reach-v3/sparse"
    ] == []


@pytest.mark.slow
def test_rl_bench_answers_bad_settings_with_a_clear_error_before_running_anything(tmp_path):
    exe = pathlib.Path(sys.executable).with_name("vlc-bench")
    for bad, says in ((["--tasks", "rech-v3"], "did you mean"), (["--seeds", "0"], "must be >= 1"),
                      (["--rewards", "bogus"], "bogus")):  # fmt: skip
        done = subprocess.run([str(exe), "rl", *bad, "--out", str(tmp_path / "rl")], capture_output=True, text=True, timeout=60)  # fmt: skip
        assert done.returncode == 2 and says in done.stderr, done.stderr
    assert not (tmp_path / "rl").exists()


def test_actor_bench_refuses_a_vector_env_of_no_sub_envs_before_starting_anything():
    from vlc_trainer.bench.options import ActorBench

    with pytest.raises(ValueError, match="each of --vec-envs must be >= 1"):
        ActorBench(vec_envs=(4, 0))
