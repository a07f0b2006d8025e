"""`vlc-bench sac`: its plain baseline is the fused update written out, and it runs."""

import json

import numpy as np
import pytest
import torch

from vlc_client.actor.sac import SAC, SACConfig
from vlc_trainer.bench.sac import ACT, OBS, PlainSAC, SACBench, plain_q_network, random_batch, run


def agent() -> SAC:
    return SAC(OBS, ACT, -np.ones(ACT), np.ones(ACT), SACConfig(hidden=(16, 16)), seed=0)


def test_the_fused_update_equals_the_plain_two_critic_update():
    fused, plain = agent(), PlainSAC(agent())  # the same seed: the same initial weights
    for step in range(6):  # both branches of the delayed actor update, Adam's moments and the targets
        torch.manual_seed(100 + step)
        fused.update(random_batch(32, seed=step))
        torch.manual_seed(100 + step)
        plain.update(random_batch(32, seed=step))
    got = [plain_q_network(fused.q, 0), plain_q_network(fused.q, 1), plain_q_network(fused.q_target, 0),
           plain_q_network(fused.q_target, 1)]  # fmt: skip
    for mine, theirs in zip(got, plain.q_networks(), strict=True):
        for g, w in zip(mine.parameters(), theirs.parameters(), strict=True):
            torch.testing.assert_close(g, w, atol=1e-5, rtol=1e-4)
    for g, w in zip(fused.actor.parameters(), plain.agent.actor.parameters(), strict=True):
        torch.testing.assert_close(g, w, atol=1e-5, rtol=1e-4)
    assert fused.alpha == pytest.approx(plain.agent.alpha, rel=1e-5)
    assert fused.alpha != 1.0  # the entropy coefficient did move


def test_the_bench_times_every_variant_and_writes_its_rows(tmp_path, capsys):
    out = tmp_path / "sac.json"
    rows = run(SACBench(sac=SACConfig(hidden=(16,), batch_size=8), threads=(1,), updates=2, repeats=1, out=str(out)))
    assert rows[0]["speedup"] == 1.0 and len(rows) == 5
    assert {r["update_every"] for r in rows} == {1, 2}
    assert all(r["ms_per_update"] > 0 for r in rows)
    assert json.loads(out.read_text()) == rows
    assert "| fused, bf16 matmuls |" in capsys.readouterr().out


def test_other_widths_take_their_turn_with_their_own_network(capsys):
    rows = run(SACBench(sac=SACConfig(hidden=(16,), batch_size=8), threads=(1,), widths=("8x2", "32x1"), updates=2,
                        repeats=1))  # fmt: skip
    names = [r["variant"] for r in rows]
    assert names[2:4] == ["fused, float32, hidden 8 x 8", "fused, float32, hidden 32"] and len(rows) == 7
    assert "| fused, float32, hidden 8 x 8 | 1 |" in capsys.readouterr().out
    assert SACBench(widths=("256x2",)).width_list() == [(256, 256)]


@pytest.mark.parametrize(
    "bad", [{"updates": 0}, {"repeats": 0}, {"threads": ()}, {"threads": (0,)}, {"widths": ("256",)},
            {"widths": ("0x2",)}, {"widths": ("ax2",)}]
)  # fmt: skip  # the SAC: its own checks
def test_bad_settings_are_refused_before_anything_runs(bad):
    with pytest.raises(ValueError, match="must be >= 1|at least one value|WIDTHxDEPTH"):
        SACBench(**bad)


def test_the_timed_sac_is_vlc_actors_own_config_under_its_flat_flags():
    import tyro

    bench = tyro.cli(
        SACBench, args=["--hidden", "256", "256", "--batch-size", "128", "--q-lr", "5e-4", "--threads", "1"]
    )
    assert bench.sac == SACConfig(hidden=(256, 256), batch_size=128, q_lr=5e-4) and bench.threads == (1,)
