"""The parts of `vlc-bench serve` one by one (the whole bench runs in test_cli.py, slow)."""

import numpy as np
import pytest

from vlc_client.bus import BusConfig, open_session
from vlc_client.server_process import ServerNotUp
from vlc_trainer.bench import serve_phases
from vlc_trainer.bench.results import write_json
from vlc_trainer.bench.serve import ServeBench
from vlc_trainer.bench.serve_actors import random_frames
from vlc_trainer.bench.serve_baselines import in_process_floor, re_encode
from vlc_trainer.bench.serve_report import print_rerun, print_table


def test_every_actor_process_shows_the_same_frames():
    frames = random_frames(8)
    assert frames.shape == (64, 8, 8, 3) and frames.dtype == np.uint8
    np.testing.assert_array_equal(frames, random_frames(8))


def test_latency_percentiles_are_in_ms():
    assert serve_phases.pct([0.001, 0.002, 0.003], 50) == pytest.approx(2.0)


def test_the_in_process_baselines_score_a_tiny_model(kit):
    model = kit.tiny_model()
    frames = random_frames(model.frame_size)
    latencies, rate = in_process_floor(model, frames, actors=2, steps=3)
    assert len(latencies) == 3 and rate > 0
    assert re_encode(model, frames, actors=2, steps=2, batched=True) > 0
    assert re_encode(model, frames, actors=2, steps=2, batched=False) > 0


def test_a_server_that_cannot_start_fails_the_bench_with_its_own_error(tmp_path, endpoint):
    bench = ServeBench(checkpoint=tmp_path / "no-such-model")
    server = serve_phases.start_bench_server(bench, endpoint)
    session = open_session(BusConfig(connect=(endpoint,)))
    try:
        with pytest.raises(ServerNotUp, match="exited with status") as caught:
            serve_phases.wait_for_bench_server(session, server)
    finally:
        session.close()
        server.wait(timeout=30)
    assert "no-such-model" in str(caught.value)  # the server's stderr, quoted


RESULTS = {
    "model": "vlc-tiny",
    "threads": 1,
    "device": "cpu",
    "graph": "trace",
    "bf16": False,
    "batch_delay_ms": 2.0,
    "actor_processes": 0,
    "rows": [
        {
            "actors": 1,
            "bus_p50_ms": 3.0,
            "bus_p99_ms": 5.0,
            "bus_steps_per_s": 300.0,
            "bus_pipelined_steps_per_s": 500.0,
            "floor_p50_ms": 2.0,
            "floor_p99_ms": 3.0,
            "floor_steps_per_s": 450.0,
            "reencode_steps_per_s": 100.0,
            "reencode_batched_steps_per_s": 150.0,
        },
    ],  # fmt: skip
    "latency_by_step": {"steps": 500, "p50_ms_steps_5_15": 3.1, "p50_ms_last_steps": 3.2},
    "memory": {
        "episodes": 128,
        "steps_each": 100,
        "rss_base_mb": 300.0,
        "rss_open_mb": 310.0,
        "rss_kb_per_episode": 80.0,
        "rss_kb_per_episode_second_half": 70.0,
        "state_kb_per_episode": 50.0,
        "feature_kb_per_step": 0.5,
    },  # fmt: skip
    "rerun": {
        "actors": 16,
        "steps_per_s": {"off": 100.0, "save": 98.0},
        "cost_vs_off_pct": {"save": 2.0},
        "server_cpu_ms_per_step": {"off": 1.0, "save": 1.1},
        "cpu_cost_vs_off_pct": {"save": 10.0},
    },  # fmt: skip
}


def test_the_report_prints_the_table_and_the_rerun_cost(capsys, tmp_path):
    print_table(RESULTS)
    print_rerun(RESULTS["rerun"])
    out = capsys.readouterr().out
    assert ("## vlc-server (vlc-tiny, cpu, --graph trace, 1 torch thread(s), --batch-delay-ms 2.0, actors as threads; "
            "medians)") in out  # fmt: skip
    assert "80.0 KB per episode (70.0 over the second half)" in out
    assert "| 1 | 3.0 / 5.0 | 2.0 / 3.0 | 300.0 / 500.0 | 450.0 | 100.0 / 150.0 | 2.0x / 3.3x |" in out
    assert "bus p50 at 1 actor vs goal 1.3 x floor + 1 ms: 3.0 vs 3.60 ms" in out
    assert "cost vs off: save 2.0%" in out and "extra vs off: save +10.0%" in out
    write_json(tmp_path / "sub" / "serve.json", RESULTS)
    assert (tmp_path / "sub" / "serve.json").read_text().endswith("}\n")


def test_the_report_prints_ours_against_the_http_peer(capsys):
    row = {**RESULTS["rows"][0], "http_p50_ms": 9.0, "http_p99_ms": 12.0, "http_steps_per_s": 100.0,
           "http_pipelined_steps_per_s": 125.0}  # fmt: skip
    print_table({**RESULTS, "rows": [row]})
    assert "| 1 | 3.0 / 5.0 | 9.0 / 12.0 | 300.0 / 500.0 | 100.0 / 125.0 | 3.0x / 4.0x |" in capsys.readouterr().out
