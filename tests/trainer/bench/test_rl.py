"""`vlc-bench rl` hands its SAC settings to every vlc-actor it starts, as vlc-actor parses them."""

import pathlib

import tyro

from vlc_client.actor.cli import Args
from vlc_client.actor.sac import SACConfig
from vlc_trainer.bench.rl import RLBench, actor_command, sac_flags


def parsed(bench: RLBench, reward: str = "dense") -> Args:
    argv = actor_command(bench, "reach-v3", reward, 1, "tcp/127.0.0.1:7447")
    assert argv[1:3] == ["-m", "vlc_client.actor.cli"]
    return tyro.cli(Args, args=argv[3:])


def test_the_default_sac_adds_no_flags_and_the_actor_gets_the_default():
    bench = RLBench(checkpoint=pathlib.Path("models/vlc-mw50"))
    assert sac_flags(bench.sac) == []
    assert parsed(bench).sac == SACConfig()


def test_changed_sac_fields_reach_the_actor():
    sac = SACConfig(hidden=(256, 256), bf16=True, update_every=2, autotune=False, q_lr=5e-4)
    bench = RLBench(checkpoint=pathlib.Path("models/vlc-mw50"), sac=sac, device="cuda", w_vlc=10.0)
    args = parsed(bench, reward="vlc")
    assert args.sac == sac and args.reward == "vlc" and args.seed == 1 and args.device == "cuda"
    assert args.w_vlc == 10.0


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
    assert json.loads((tmp_path / "docs" / "bench-rl.json").read_text()) == summary
    assert "| reach-v3 (critic, 0.55) |" in capsys.readouterr().out
