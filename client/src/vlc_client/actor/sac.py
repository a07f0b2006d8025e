"""Soft Actor-Critic for one Meta-World task, in the style of CleanRL's sac_continuous_action.

The paper trains its policies with SAC (§4, App. C.2): three hidden layers of 400 units for
the actor and both critics, Adam; everything else here is CleanRL's default (twin Q with
target networks, tau 0.005, automatic entropy tuning, policy updated every 2nd step).
Torch here is the policy's, never the reward model's: rewards come from the bus.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


@dataclasses.dataclass(frozen=True)
class SACConfig:
    """SAC hyper-parameters (paper: 3 x 400 hidden units; CleanRL defaults otherwise)."""

    hidden: tuple[int, ...] = (400, 400, 400)
    """Hidden layer widths of the actor and of each critic."""
    gamma: float = 0.99
    """Discount."""
    tau: float = 0.005
    """Target network smoothing."""
    batch_size: int = 256
    """Transitions per update."""
    policy_lr: float = 3e-4
    """Actor learning rate (Adam)."""
    q_lr: float = 1e-3
    """Critic learning rate (Adam)."""
    policy_frequency: int = 2
    """Update the actor (that many times) every this many critic updates."""
    alpha: float = 0.2
    """Entropy coefficient when not tuned."""
    autotune: bool = True
    """Tune the entropy coefficient towards -|A| entropy."""


def mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class QNetwork(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.net = mlp([obs_dim + act_dim, *hidden, 1])

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, act], dim=1))  # (B, 1)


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

    def __init__(self, obs_dim: int, act_dim: int, size: int, seed: int = 0) -> None:
        self.obs = np.zeros((size, obs_dim), np.float32)
        self.next_obs = np.zeros((size, obs_dim), np.float32)
        self.act = np.zeros((size, act_dim), np.float32)
        self.rew = np.zeros(size, np.float32)
        self.done = np.zeros(size, np.float32)
        # False while a transition's reward is still on its way (pipelined actors).
        self.ready = np.zeros(size, bool)
        self.size, self.n, self.i = size, 0, 0
        self.rng = np.random.default_rng(seed)

    def add(self, obs, act, rew: float, next_obs, terminated: bool, ready: bool = True) -> int:
        """Store one transition; returns its slot, for `fill` when the reward comes later."""
        slot = self.i
        self.obs[slot], self.act[slot], self.rew[slot] = obs, act, rew
        self.next_obs[slot], self.done[slot], self.ready[slot] = next_obs, float(terminated), ready
        self.i = (self.i + 1) % self.size
        self.n = min(self.n + 1, self.size)
        return slot

    def fill(self, slot: int, rew: float) -> None:
        """The reward of a stored transition has arrived: it may now be trained on."""
        self.rew[slot], self.ready[slot] = rew, True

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


class SAC:
    def __init__(self, obs_dim: int, act_dim: int, low: np.ndarray, high: np.ndarray, config: SACConfig, seed: int):
        torch.manual_seed(seed)
        self.config = config
        self.actor = Actor(obs_dim, act_dim, config.hidden, low, high)
        self.q1, self.q2 = QNetwork(obs_dim, act_dim, config.hidden), QNetwork(obs_dim, act_dim, config.hidden)
        self.q1_target, self.q2_target = (
            QNetwork(obs_dim, act_dim, config.hidden),
            QNetwork(obs_dim, act_dim, config.hidden),
        )
        self.q1_target.load_state_dict(self.q1.state_dict())
        self.q2_target.load_state_dict(self.q2.state_dict())
        self.q_optimizer = torch.optim.Adam([*self.q1.parameters(), *self.q2.parameters()], lr=config.q_lr)
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=config.policy_lr)
        self.target_entropy = -float(act_dim)
        self.log_alpha = torch.zeros(1, requires_grad=True)
        self.alpha_optimizer = torch.optim.Adam([self.log_alpha], lr=config.q_lr)
        self.alpha = self.log_alpha.exp().item() if config.autotune else config.alpha
        self.updates = 0

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        action, _, mean = self.actor.sample(torch.as_tensor(obs, dtype=torch.float32).unsqueeze(0))
        return (mean if deterministic else action)[0].numpy()

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        c = self.config
        with torch.no_grad():
            next_action, next_log_pi, _ = self.actor.sample(batch["next_obs"])
            next_q = torch.min(
                self.q1_target(batch["next_obs"], next_action), self.q2_target(batch["next_obs"], next_action)
            )  # (B, 1)
            target = batch["rew"] + (1 - batch["done"]) * c.gamma * (next_q - self.alpha * next_log_pi).view(-1)  # (B,)
        q1 = self.q1(batch["obs"], batch["act"]).view(-1)  # (B,)
        q2 = self.q2(batch["obs"], batch["act"]).view(-1)  # (B,)
        q_loss = F.mse_loss(q1, target) + F.mse_loss(q2, target)
        self.q_optimizer.zero_grad()
        q_loss.backward()
        self.q_optimizer.step()
        stats = {"q_loss": q_loss.item(), "q": q1.mean().item(), "alpha": self.alpha}
        if self.updates % c.policy_frequency == 0:
            for _ in range(c.policy_frequency):  # delayed, but as many actor updates in total
                action, log_pi, _ = self.actor.sample(batch["obs"])
                q = torch.min(self.q1(batch["obs"], action), self.q2(batch["obs"], action))  # (B, 1)
                actor_loss = (self.alpha * log_pi - q).mean()
                self.actor_optimizer.zero_grad()
                actor_loss.backward()
                self.actor_optimizer.step()
                stats["actor_loss"] = actor_loss.item()
                if c.autotune:
                    with torch.no_grad():
                        _, log_pi, _ = self.actor.sample(batch["obs"])
                    alpha_loss = (-self.log_alpha.exp() * (log_pi + self.target_entropy)).mean()
                    self.alpha_optimizer.zero_grad()
                    alpha_loss.backward()
                    self.alpha_optimizer.step()
                    self.alpha = self.log_alpha.exp().item()
        for net, target_net in ((self.q1, self.q1_target), (self.q2, self.q2_target)):
            for p, tp in zip(net.parameters(), target_net.parameters(), strict=True):
                tp.data.mul_(1 - c.tau).add_(c.tau * p.data)
        self.updates += 1
        return stats

    def state_dict(self) -> dict[str, Any]:
        """Every tensor, flat, for safetensors (the policy checkpoint never pickles)."""
        tensors = {}
        for name in ("actor", "q1", "q2", "q1_target", "q2_target"):
            tensors.update(
                {f"{name}.{k}": v.detach().contiguous() for k, v in getattr(self, name).state_dict().items()}
            )
        tensors["log_alpha"] = self.log_alpha.detach().clone()
        return tensors
