"""`vlc-bench sac`: what one SAC update costs on this machine, per variant, per env step.

Every variant updates on the same random batch of Meta-World-sized transitions (39-d
observations, 4-d actions); the variants take turns within each repeat (so a noisy neighbour
hits them alike) and the median over repeats is reported, with the ratio to the plain update:
CleanRL's form with two separate Q-networks and unfused Adam, the baseline the fused
`vlc_client.actor.sac.SAC` must equal (tests/trainer/bench/test_sac.py checks it does).
"ms per env step" divides by `update_every`: the cost of SAC's learning per environment step.
`--widths` adds the fused float32 update of other networks (e.g. CleanRL's 2 x 256) to the same turns,
so the cost of a width is a ratio measured in one run.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vlc_client.actor.sac import SAC, mlp
from vlc_trainer.bench.options import SACBench
from vlc_trainer.bench.results import write_json

OBS, ACT = 39, 4  # Meta-World v3


class PlainSAC:
    """CleanRL's sac_continuous_action update with two separate Q MLPs: the baseline.

    It borrows the actor, the entropy tuning and their optimisers of a fused `SAC` built with
    the same seed, so both start from the same weights; its Q-networks copy the fused twin's.
    """

    def __init__(self, agent: SAC) -> None:
        self.agent = agent
        self.q1, self.q2 = (plain_q_network(agent.q, i) for i in (0, 1))
        self.q1_target, self.q2_target = (plain_q_network(agent.q_target, i) for i in (0, 1))
        params = [*self.q1.parameters(), *self.q2.parameters()]
        self.q_optimizer = torch.optim.Adam(params, lr=agent.config.q_lr)
        self.actor_optimizer = torch.optim.Adam(agent.actor.parameters(), lr=agent.config.policy_lr)

    def q_networks(self) -> tuple[nn.Sequential, ...]:
        return self.q1, self.q2, self.q1_target, self.q2_target

    def update(self, batch: dict[str, torch.Tensor]) -> None:
        agent, c = self.agent, self.agent.config
        q1, q2, q1_t, q2_t = self.q_networks()

        def sa(obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
            return torch.cat([obs, act], 1)  # (B, obs + act)

        with torch.no_grad():
            next_action, next_log_pi, _ = agent.actor.sample(batch["next_obs"])
            next_sa = sa(batch["next_obs"], next_action)
            next_q = torch.min(q1_t(next_sa), q2_t(next_sa))  # (B, 1)
            target = batch["rew"] + (1 - batch["done"]) * c.gamma * (next_q - agent.alpha * next_log_pi).view(-1)
        now = sa(batch["obs"], batch["act"])
        q_loss = F.mse_loss(q1(now).view(-1), target) + F.mse_loss(q2(now).view(-1), target)
        self.q_optimizer.zero_grad()
        q_loss.backward()
        self.q_optimizer.step()
        if agent.updates % c.policy_frequency == 0:
            for _ in range(c.policy_frequency):
                action, log_pi, _ = agent.actor.sample(batch["obs"])
                q = torch.min(q1(sa(batch["obs"], action)), q2(sa(batch["obs"], action)))  # (B, 1)
                actor_loss = (agent.alpha * log_pi - q).mean()
                self.actor_optimizer.zero_grad()
                actor_loss.backward()
                self.actor_optimizer.step()
                if c.autotune:
                    with torch.no_grad():
                        _, log_pi, _ = agent.actor.sample(batch["obs"])
                    alpha_loss = (-agent.log_alpha.exp() * (log_pi + agent.target_entropy)).mean()
                    agent.alpha_optimizer.zero_grad()
                    alpha_loss.backward()
                    agent.alpha_optimizer.step()
                    agent.alpha = agent.log_alpha.exp().item()
        for net, target_net in ((q1, q1_t), (q2, q2_t)):
            for p, tp in zip(net.parameters(), target_net.parameters(), strict=True):
                tp.data.mul_(1 - c.tau).add_(c.tau * p.data)
        agent.updates += 1


def plain_q_network(twin: nn.Module, i: int) -> nn.Sequential:
    """Q-network i of a `TwinQ` as an ordinary nn.Linear MLP with the same weights."""
    sizes = [twin.weights[0].shape[1], *(w.shape[2] for w in twin.weights)]
    net = mlp(sizes)
    linears = [m for m in net if isinstance(m, nn.Linear)]
    with torch.no_grad():
        for linear, w, b in zip(linears, twin.weights, twin.biases, strict=True):
            linear.weight.copy_(w[i].T)  # (out, in)
            linear.bias.copy_(b[i, 0])  # (out,)
    return net


def random_batch(n: int, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {"obs": torch.randn(n, OBS, generator=g), "act": torch.rand(n, ACT, generator=g) * 2 - 1,
            "rew": torch.randn(n, generator=g), "next_obs": torch.randn(n, OBS, generator=g),
            "done": (torch.rand(n, generator=g) < 0.01).float()}  # fmt: skip


def new_agent(bench: SACBench, **config: Any) -> SAC:
    return SAC(OBS, ACT, -np.ones(ACT), np.ones(ACT), dataclasses.replace(bench.sac, **config), seed=0)


def run(bench: SACBench) -> list[dict[str, Any]]:
    batch = random_batch(bench.sac.batch_size)
    # (name, threads, update_every, update function)
    variants: list[tuple[str, int, int, Callable[[dict[str, torch.Tensor]], Any]]] = [
        ("plain (CleanRL's form, two Q MLPs)", bench.threads[0], 1, PlainSAC(new_agent(bench)).update)
    ]
    for threads in bench.threads:
        variants.append((f"fused, float32, {threads} thread(s)", threads, 1, new_agent(bench).update))
    first = bench.threads[0]
    for hidden in bench.width_list():
        variants.append((f"fused, float32, hidden {' x '.join(map(str, hidden))}", first, 1,
                         new_agent(bench, hidden=hidden).update))  # fmt: skip
    variants += [
        ("fused, bf16 matmuls", first, 1, new_agent(bench, bf16=True).update),
        ("fused, float32, update every 2 steps", first, 2, new_agent(bench, update_every=2).update),
        ("fused, bf16, update every 2 steps", first, 2, new_agent(bench, bf16=True, update_every=2).update),
    ]
    times: dict[str, list[float]] = {name: [] for name, *_ in variants}
    before = torch.get_num_threads()
    try:
        for _name, threads, _, update in variants:  # warm-up (allocations, oneDNN kernels)
            torch.set_num_threads(threads)
            for _ in range(5):
                update(batch)
        for _ in range(bench.repeats):
            for name, threads, _, update in variants:
                torch.set_num_threads(threads)
                start = time.perf_counter()
                for _ in range(bench.updates):
                    update(batch)
                times[name].append((time.perf_counter() - start) / bench.updates * 1000)
    finally:
        torch.set_num_threads(before)
    base = statistics.median(times[variants[0][0]])
    rows = []
    for name, threads, every, _ in variants:
        ms = statistics.median(times[name])
        rows.append({"variant": name, "threads": threads, "update_every": every, "ms_per_update": round(ms, 2),
                     "ms_per_env_step": round(ms / every, 2), "speedup": round(base / (ms / every), 2)})  # fmt: skip
    hidden = " x ".join(map(str, bench.sac.hidden))
    print(f"\n## One SAC update, batch {bench.sac.batch_size}, hidden {hidden} (median of {bench.repeats} repeats "
          f"of {bench.updates} updates)")  # fmt: skip
    print("| variant | threads | ms per update | ms per env step | speed-up per env step |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['variant']} | {r['threads']} | {r['ms_per_update']} | {r['ms_per_env_step']} | {r['speedup']} x |")
    write_json(bench.out, rows)
    return rows
