"""The fused SAC: its twin critics, the bf16 option and fewer updates per step.

That its update equals the plain two-network form is checked beside that form, the baseline
of `vlc-bench sac` (tests/trainer/bench/test_sac.py).
"""

import numpy as np
import pytest
import torch

from vlc_client.actor.sac import SAC, SACConfig

OBS, ACT = 7, 3


def batch(seed: int, n: int = 32) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {"obs": torch.randn(n, OBS, generator=g), "act": torch.rand(n, ACT, generator=g) * 2 - 1,
            "rew": torch.randn(n, generator=g), "next_obs": torch.randn(n, OBS, generator=g),
            "done": (torch.rand(n, generator=g) < 0.1).float()}  # fmt: skip


def make_agent(**config) -> SAC:
    return SAC(OBS, ACT, -np.ones(ACT), np.ones(ACT), SACConfig(hidden=(16, 16), **config), seed=0)


def test_the_two_critics_start_different_and_their_targets_equal_them():
    agent = make_agent()
    first = agent.q.weights[0]  # (2, obs + act, 16)
    assert not torch.equal(first[0], first[1])
    assert all(torch.equal(p, t) for p, t in zip(agent.q.parameters(), agent.q_target.parameters(), strict=True))
    assert not any(t.requires_grad for t in agent.q_target.parameters())
    q = agent.q(torch.zeros(5, OBS), torch.zeros(5, ACT))
    assert q.shape == (2, 5) and not torch.equal(q[0], q[1])


def test_an_update_moves_the_critics_and_their_targets_follow_slowly():
    agent = make_agent()
    before = [p.detach().clone() for p in agent.q.parameters()]
    targets = [t.detach().clone() for t in agent.q_target.parameters()]
    agent.update(batch(0))
    moved = [(p - b).abs().max().item() for p, b in zip(agent.q.parameters(), before, strict=True)]
    followed = [(t - b).abs().max().item() for t, b in zip(agent.q_target.parameters(), targets, strict=True)]
    assert min(moved) > 0
    ratios = [f / m for f, m in zip(followed, moved, strict=True)]  # each tensor's target moved tau of its step
    assert min(ratios) == pytest.approx(agent.config.tau, rel=0.01) and max(ratios) == pytest.approx(
        agent.config.tau, rel=0.01
    )
    assert all(p.requires_grad for p in agent.q.parameters())  # given back after the actor's step


def test_bf16_updates_stay_close_to_float32_and_update_every_skips_steps():
    exact, fast = make_agent(), make_agent(bf16=True)
    torch.manual_seed(0)
    exact_stats = exact.update(batch(0))
    torch.manual_seed(0)
    fast_stats = fast.update(batch(0))
    assert fast_stats["q_loss"] == pytest.approx(exact_stats["q_loss"], rel=0.05)
    assert all(p.dtype == torch.float32 for p in fast.q.parameters())  # the weights stay float32
    every3 = make_agent(update_every=3)
    assert [s for s in range(1, 10) if every3.due(s)] == [3, 6, 9]
    with pytest.raises(ValueError, match="update-every"):
        SACConfig(update_every=0)


def test_bf16_units_are_told_from_the_cpu_flags():
    from vlc_client.actor.sac_config import cpu_has_bf16_units

    sapphire = "processor\t: 0\nflags\t\t: fpu avx2 avx512f amx_bf16 amx_tile\n"
    epyc = "processor\t: 0\nflags\t\t: fpu avx2 fma sha_ni\n"
    assert cpu_has_bf16_units(sapphire) is True and cpu_has_bf16_units(epyc) is False
    assert cpu_has_bf16_units("no flags line here") is None
