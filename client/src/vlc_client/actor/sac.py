"""Soft Actor-Critic for one Meta-World task, in the style of CleanRL's sac_continuous_action.

SAC's own critics are called Q-networks here: "critic" in this project means the reward model.

The paper trains its policies with SAC (§4, App. C.2): three hidden layers of 400 units for
the actor and both Q-networks, Adam; everything else here is CleanRL's default (twin Q with
target networks, tau 0.005, automatic entropy tuning, policy updated every 2nd step).
Torch here is the policy's, never the reward model's: rewards come from the bus.

Made cheaper for a CPU without changing the update (tests/trainer/bench/test_sac.py checks it
against the plain two-network form, the baseline of `vlc-bench sac`, step by step): the two
Q-networks are one `TwinQ` whose layers hold both weight matrices, so one batched matmul runs
both; Adam is the fused kernel; the actor's step does not compute gradients for the
Q-networks' weights it never applies.
Optional, and changing the numbers: `update_every` (one update every k env steps) and
`bf16` (bfloat16 matmuls, which the AMX units of recent Xeons run several times faster).
`vlc-bench sac` measures each.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vlc_client.actor.checkpoint import generator_state, load_optimizer, optimizer_tensors, restore_generator
from vlc_client.actor.sac_config import SACConfig  # noqa: F401  (re-exported: torch-free, for --help)

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


def mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class TwinQ(nn.Module):
    """Two Q networks Q_1, Q_2 (obs, act) -> value in one module: layer l holds both weight
    matrices as (2, in, out), so `torch.baddbmm` runs both Q-networks in one call. Each Q-network is
    initialised as an `nn.Linear` MLP would be (uniform in ±1/sqrt(fan_in))."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        sizes = [obs_dim + act_dim, *hidden, 1]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
            bound = fan_in**-0.5
            self.weights.append(nn.Parameter(torch.empty(2, fan_in, fan_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(2, 1, fan_out).uniform_(-bound, bound)))

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        x = torch.cat([obs, act], dim=1).expand(2, -1, -1)  # (2, B, obs + act): one copy per Q-network
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = torch.baddbmm(b, x, w)  # (2, B, out_i)
            if i < last:
                x = F.relu(x)
        return x.squeeze(-1).float()  # (2, B): Q_1 and Q_2 (float32 under bf16 autocast too)


class Actor(nn.Module):
    """A tanh-squashed Gaussian policy, scaled to the action box."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], low: np.ndarray, high: np.ndarray):
        super().__init__()
        self.trunk = mlp([obs_dim, *hidden])
        self.trunk.append(nn.ReLU())
        self.mean = nn.Linear(hidden[-1], act_dim)
        self.log_std = nn.Linear(hidden[-1], act_dim)
        self.register_buffer("scale", torch.tensor((high - low) / 2.0, dtype=torch.float32))
        self.register_buffer("bias", torch.tensor((high + low) / 2.0, dtype=torch.float32))

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.trunk(obs)  # (B, H)
        log_std = torch.tanh(self.log_std(h))  # (B, A) in (-1, 1)
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (log_std + 1)  # (B, A)
        return self.mean(h), log_std

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(action, log-probability, deterministic action), each (B, A) / (B, 1)."""
        mean, log_std = self(obs)
        normal = torch.distributions.Normal(mean, log_std.exp())
        u = normal.rsample()  # (B, A): reparameterised
        squashed = torch.tanh(u)  # (B, A)
        action = squashed * self.scale + self.bias  # (B, A)
        # Change of variables through tanh and the affine scaling.
        log_prob = normal.log_prob(u) - torch.log(self.scale * (1 - squashed.pow(2)) + 1e-6)  # (B, A)
        return action, log_prob.sum(1, keepdim=True), torch.tanh(mean) * self.scale + self.bias


class ReplayBuffer:
    """Fixed-size ring of transitions (numpy); `add` writes one, `sample` draws a batch."""

    FIELDS = ("obs", "next_obs", "act", "rew", "done", "ready")

    def __init__(self, obs_dim: int, act_dim: int, size: int, seed: int = 0) -> None:
        self.obs = np.zeros((size, obs_dim), np.float32)
        self.next_obs = np.zeros((size, obs_dim), np.float32)
        self.act = np.zeros((size, act_dim), np.float32)
        self.rew = np.zeros(size, np.float32)
        self.done = np.zeros(size, np.float32)
        # False while a transition's reward is still on its way (pipelined actors).
        self.ready = np.zeros(size, bool)
        self.size, self.n, self.i = size, 0, 0
        self.added = 0  # transitions ever added: slot s last written at add number k holds it while added - k <= size
        self.rng = np.random.default_rng(seed)

    def add(self, obs, act, rew: float, next_obs, terminated: bool, ready: bool = True) -> int:
        """Store one transition; returns its slot, for `fill` when the reward comes later."""
        slot = self.i
        self.obs[slot], self.act[slot], self.rew[slot] = obs, act, rew
        self.next_obs[slot], self.done[slot], self.ready[slot] = next_obs, float(terminated), ready
        self.i = (self.i + 1) % self.size
        self.n = min(self.n + 1, self.size)
        self.added += 1
        return slot

    def fill(self, slot: int, rew: float) -> None:
        """The reward of a stored transition has arrived: it may now be trained on."""
        self.rew[slot], self.ready[slot] = rew, True

    def relabel(self, slots: np.ndarray, rew: np.ndarray) -> None:
        """New rewards for stored transitions whose rewards are in (a newer critic's, `actor.relabelling`)."""
        self.rew[slots] = rew

    def sample(self, batch: int) -> dict[str, torch.Tensor]:
        """A batch of transitions whose rewards are in (never one still waiting for its reward)."""
        if not self.ready[: self.n].any():
            raise RuntimeError("no transition has its reward yet")
        idx = self.rng.integers(0, self.n, batch)
        waiting = ~self.ready[idx]
        while waiting.any():  # few ever wait (the pipeline is shallow): redraw those
            idx[waiting] = self.rng.integers(0, self.n, int(waiting.sum()))
            waiting = ~self.ready[idx]
        return {k: torch.from_numpy(getattr(self, k)[idx]) for k in ("obs", "act", "rew", "next_obs", "done")}

    def checkpoint(self) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
        """The filled rows as tensors, the ring's counters and sampler as JSON (`actor.checkpoint`)."""
        rows = {f"buffer.{k}": torch.from_numpy(getattr(self, k)[: self.n].copy()) for k in self.FIELDS}
        return rows, {"i": self.i, "n": self.n, "added": self.added, "rng": generator_state(self.rng)}

    def restore(self, tensors: dict[str, torch.Tensor], state: dict[str, Any]) -> None:
        if state["n"] > self.size:
            raise ValueError(f"the checkpoint's replay buffer holds {state['n']} transitions, this one {self.size}")
        for k in self.FIELDS:
            getattr(self, k)[: state["n"]] = tensors[f"buffer.{k}"].numpy()
        self.i, self.n, self.added = state["i"], state["n"], state["added"]
        restore_generator(self.rng, state["rng"])


class SAC:
    def __init__(
        self, obs_dim: int, act_dim: int, low: np.ndarray, high: np.ndarray, config: SACConfig, seed: int,
        device: str = "cpu",
    ):  # fmt: skip
        torch.manual_seed(seed)  # the weights are drawn on the CPU, so a seed gives them on any device
        self.config, self.device = config, torch.device(device)
        self.actor = Actor(obs_dim, act_dim, config.hidden, low, high).to(self.device)
        self.q = TwinQ(obs_dim, act_dim, config.hidden).to(self.device)
        self.q_target = TwinQ(obs_dim, act_dim, config.hidden).to(self.device)
        self.q_target.load_state_dict(self.q.state_dict())
        self.q_target.requires_grad_(False)
        self.q_optimizer = torch.optim.Adam(self.q.parameters(), lr=config.q_lr, fused=True)
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=config.policy_lr, fused=True)
        self.target_entropy = -float(act_dim)
        self.log_alpha = torch.zeros(1, requires_grad=True, device=self.device)
        self.alpha_optimizer = torch.optim.Adam([self.log_alpha], lr=config.q_lr)
        self.alpha = self.log_alpha.exp().item() if config.autotune else config.alpha
        self.updates = 0

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        obs_t = torch.as_tensor(obs, dtype=torch.float32, device=self.device).unsqueeze(0)  # (1, obs)
        action, _, mean = self.actor.sample(obs_t)
        return (mean if deterministic else action)[0].cpu().numpy()

    def due(self, step: int) -> bool:
        """Whether env step `step` (counted from 1) is one that updates (every `update_every`th)."""
        return step % self.config.update_every == 0

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        batch = {k: v.to(self.device, non_blocking=True) for k, v in batch.items()}
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.config.bf16):
            return self._update(batch)

    def _update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        c = self.config
        with torch.no_grad():
            next_action, next_log_pi, _ = self.actor.sample(batch["next_obs"])
            next_q = self.q_target(batch["next_obs"], next_action).min(dim=0).values  # (B,): the smaller Q
            soft_next = next_q - self.alpha * next_log_pi.float().view(-1)  # (B,)
            target = batch["rew"] + (1 - batch["done"]) * c.gamma * soft_next  # (B,)
        q = self.q(batch["obs"], batch["act"])  # (2, B)
        q_loss = (q - target).pow(2).mean(dim=1).sum()  # MSE of each Q-network, summed
        self.q_optimizer.zero_grad()
        q_loss.backward()
        self.q_optimizer.step()
        stats = {"q_loss": q_loss.item(), "q": q[0].mean().item(), "alpha": self.alpha}
        if self.updates % c.policy_frequency == 0:
            self.q.requires_grad_(False)  # the actor's loss needs dQ/daction, not the Q-networks' weight gradients
            for _ in range(c.policy_frequency):  # delayed, but as many actor updates in total
                action, log_pi, _ = self.actor.sample(batch["obs"])
                q_pi = self.q(batch["obs"], action).min(dim=0).values  # (B,)
                actor_loss = (self.alpha * log_pi.float().view(-1) - q_pi).mean()
                self.actor_optimizer.zero_grad()
                actor_loss.backward()
                self.actor_optimizer.step()
                stats["actor_loss"] = actor_loss.item()
                if c.autotune:
                    with torch.no_grad():
                        _, log_pi, _ = self.actor.sample(batch["obs"])
                    alpha_loss = (-self.log_alpha.exp() * (log_pi.float() + self.target_entropy)).mean()
                    self.alpha_optimizer.zero_grad()
                    alpha_loss.backward()
                    self.alpha_optimizer.step()
                    self.alpha = self.log_alpha.exp().item()
            self.q.requires_grad_(True)
        with torch.no_grad():
            for p, tp in zip(self.q.parameters(), self.q_target.parameters(), strict=True):
                tp.lerp_(p, c.tau)  # tp <- (1 - tau) tp + tau p
        self.updates += 1
        return stats

    def state_dict(self) -> dict[str, Any]:
        """Every tensor, flat, for safetensors (the policy checkpoint never pickles)."""
        tensors = {}
        for name in ("actor", "q", "q_target"):
            tensors.update(
                {f"{name}.{k}": v.detach().cpu().contiguous() for k, v in getattr(self, name).state_dict().items()}
            )
        tensors["log_alpha"] = self.log_alpha.detach().cpu().clone()
        return tensors

    OPTIMIZERS = ("q_optimizer", "actor_optimizer", "alpha_optimizer")

    def checkpoint(self) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
        """All an update depends on, for a run's checkpoint (`actor.checkpoint`): the weights and
        Adam's moments as tensors; the update count, the entropy coefficient and Adam's settings as JSON."""
        tensors, state = self.state_dict(), {"updates": self.updates, "alpha": self.alpha}
        for name in self.OPTIMIZERS:
            moments, state[name] = optimizer_tensors(name, getattr(self, name))
            tensors |= moments
        return tensors, state

    def restore(self, tensors: dict[str, torch.Tensor], state: dict[str, Any]) -> None:
        for name in ("actor", "q", "q_target"):
            prefix = f"{name}."
            weights = {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}
            getattr(self, name).load_state_dict(weights)
        with torch.no_grad():
            self.log_alpha.copy_(tensors["log_alpha"])
        for name in self.OPTIMIZERS:
            load_optimizer(name, getattr(self, name), tensors, state[name])
        self.updates, self.alpha = state["updates"], state["alpha"]
