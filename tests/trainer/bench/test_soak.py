"""vlc-bench soak on tiny settings: real actor processes against a real server, nothing lost."""

import pytest
import torch

from vlc_service import checkpoint
from vlc_service.model import Critic, ModelConfig
from vlc_trainer.bench.soak import SoakBench, count, run


@pytest.mark.slow  # 18 processes (10 s)
def test_a_tiny_soak_loses_duplicates_and_reorders_nothing_and_frees_every_episode(tmp_path, capsys):
    torch.manual_seed(0)
    checkpoint.save(tmp_path / "tiny", Critic(ModelConfig.tiny()), extra={"render": {"width": 32, "height": 32}})
    bench = SoakBench(actors=2, steps=40, episode_steps=10, checkpoint=tmp_path / "tiny", json_out=tmp_path / "s.json")
    r = run(bench)
    assert r["observations"] == 80 and (r["lost"], r["duplicated"], r["out_of_order"], r["errors"]) == (0, 0, 0, 0)
    assert r["episodes_opened"] == 8 and r["live_episodes_at_end"] == 0  # every episode ended and was freed
    assert r["rss_end_bytes"] > 0 and r["p99_ms"] >= r["p50_ms"] > 0
    assert "| lost | duplicated | out of order |" in capsys.readouterr().out and (tmp_path / "s.json").exists()


def test_the_counts_catch_a_lost_a_duplicated_and_a_reordered_answer():
    log = {"sent": [["e0", 0, 0.0], ["e0", 1, 0.1], ["e0", 2, 0.2], ["e1", 0, 0.3]],
           "answers": [["reward", "e0", 0, 0.05], ["reward", "e0", 2, 0.25], ["reward", "e0", 1, 0.26],
                       ["reward", "e0", 1, 0.27]]}  # fmt: skip
    r = count([log], SoakBench(actors=1, steps=4, episode_steps=3))
    assert (r["lost"], r["duplicated"], r["out_of_order"]) == (1, 1, 2)


def test_steady_growth_leaves_out_the_warm_up_step_and_counts_steps_after_it():
    from vlc_trainer.bench.soak import steady_growth

    mib = 1 << 20
    samples = [(0.0, 100 * mib), (10.0, 600 * mib), (20.0, 600 * mib), (30.0, 601 * mib), (40.0, 602 * mib)]
    # 2000 answers after t=10 (the first sample past a quarter of the 40 s), 500 before it.
    log = {"answers": [["reward", "e", i, 5.0] for i in range(500)] + [["reward", "e", i, 25.0] for i in range(2000)]}
    assert steady_growth(samples, 602 * mib, [log]) == round(2 * mib / 2000 * 1000)  # 1 MiB per 1000, not 251
    assert steady_growth(samples[:2], 602 * mib, [log]) is None  # too few samples to say
