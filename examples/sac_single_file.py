"""SAC in one file, in the style of CleanRL, on `vlc/<task>`: the critic's reward over the bus.

    vlc-server &                                  # the critic (models/vlc-mw50), on loopback
    python examples/sac_single_file.py --task reach-v3 --total-steps 20000

What a user of a single-file RL library writes around the env: nothing of this project but
`gymnasium.make("vlc/<task>")` and the scaling wrapper. The rendering happens before any
optimiser step, which loads torch's Triton: the env makes that order safe (the project's
renderer loads Triton's library first). It prints one line per finished episode.
"""

from __future__ import annotations

import argparse
import random

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

import vlc_client.sim  # noqa: F401  (registers vlc/<task>)
from vlc_client.reward_env import NormalizeVLCReward


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="reach-v3", help="Meta-World v3 task (its caption is the critic's)")
    p.add_argument("--connect", default="tcp/127.0.0.1:7447", help="the vlc-server's endpoint")
    p.add_argument("--namespace", default="default")
    p.add_argument("--total-steps", type=int, default=20_000)
    p.add_argument("--learning-starts", type=int, default=1000, help="random steps before the first update")
    p.add_argument("--episode-steps", type=int, default=200)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--hidden", type=int, default=256)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--tau", type=float, default=0.005)
    p.add_argument("--seed", type=int, default=0)
    return p.parse_args(argv)


def mlp(inputs: int, outputs: int, hidden: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(inputs, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                         nn.Linear(hidden, outputs))  # fmt: skip


class Actor(nn.Module):
    """A tanh-squashed Gaussian policy over actions in [-1, 1]."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int) -> None:
        super().__init__()
        self.net = mlp(obs_dim, 2 * act_dim, hidden)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = self.net(obs).chunk(2, dim=-1)  # (B, A) each
        std = log_std.clamp(-5, 2).exp()  # (B, A)
        raw = mean + std * torch.randn_like(mean)  # (B, A), reparameterised
        action = torch.tanh(raw)  # (B, A)
        normal = torch.distributions.Normal(mean, std)
        log_prob = (normal.log_prob(raw) - torch.log(1 - action.pow(2) + 1e-6)).sum(-1)  # (B,)
        return action, log_prob


class Replay:
    """A ring of transitions in numpy arrays."""

    def __init__(self, capacity: int, obs_dim: int, act_dim: int) -> None:
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.act = np.zeros((capacity, act_dim), np.float32)
        self.rew = np.zeros(capacity, np.float32)
        self.done = np.zeros(capacity, np.float32)  # terminated only: a time limit bootstraps
        self.size, self.next = 0, 0

    def add(self, obs, act, rew, next_obs, terminated) -> None:
        i = self.next
        self.obs[i], self.act[i], self.rew[i], self.next_obs[i], self.done[i] = obs, act, rew, next_obs, terminated
        self.next, self.size = (i + 1) % len(self.rew), min(self.size + 1, len(self.rew))

    def sample(self, n: int, rng: np.random.Generator) -> list[torch.Tensor]:
        idx = rng.integers(0, self.size, n)
        return [torch.as_tensor(a[idx]) for a in (self.obs, self.act, self.rew, self.next_obs, self.done)]


def main(argv: list[str] | None = None) -> dict[str, float]:
    args = parse_args(argv)
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    env = gym.make(f"vlc/{args.task}", connect=args.connect, namespace=args.namespace,
                   max_episode_steps=args.episode_steps)  # fmt: skip
    env = NormalizeVLCReward(env)  # the paper's scaling of the critic's term
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    actor = Actor(obs_dim, act_dim, args.hidden)
    q1, q2 = mlp(obs_dim + act_dim, 1, args.hidden), mlp(obs_dim + act_dim, 1, args.hidden)
    q1_target, q2_target = mlp(obs_dim + act_dim, 1, args.hidden), mlp(obs_dim + act_dim, 1, args.hidden)
    q1_target.load_state_dict(q1.state_dict())
    q2_target.load_state_dict(q2.state_dict())
    q_opt = torch.optim.Adam([*q1.parameters(), *q2.parameters()], lr=args.lr)
    actor_opt = torch.optim.Adam(actor.parameters(), lr=args.lr)
    log_alpha = torch.zeros(1, requires_grad=True)
    alpha_opt = torch.optim.Adam([log_alpha], lr=args.lr)
    target_entropy = -float(act_dim)
    replay = Replay(args.total_steps, obs_dim, act_dim)

    obs, _ = env.reset(seed=args.seed)
    episode_return, episodes, updates, last = 0.0, 0, 0, {}
    for step in range(args.total_steps):
        if step < args.learning_starts:
            action = env.action_space.sample()
        else:
            with torch.no_grad():
                action = actor(torch.as_tensor(obs, dtype=torch.float32)[None])[0][0].numpy()
        next_obs, reward, terminated, truncated, info = env.step(action)
        replay.add(obs, action, reward, next_obs, terminated)
        obs, episode_return = next_obs, episode_return + float(reward)
        if terminated or truncated:
            episodes += 1
            last = {"episode": episodes, "return": episode_return, "success": float(info.get("success", 0.0))}
            print(f"step {step + 1}: episode {episodes} return {episode_return:.2f} success {last['success']:.0f}")
            obs, _ = env.reset()
            episode_return = 0.0
        if step < args.learning_starts:
            continue
        o, a, r, o2, d = replay.sample(args.batch_size, rng)  # (B, O), (B, A), (B,), (B, O), (B,)
        alpha = log_alpha.exp().detach()  # (1,)
        with torch.no_grad():
            a2, logp2 = actor(o2)  # (B, A), (B,)
            x2 = torch.cat([o2, a2], -1)  # (B, O + A)
            q_next = torch.min(q1_target(x2), q2_target(x2)).squeeze(-1) - alpha * logp2  # (B,)
            target = r + args.gamma * (1 - d) * q_next  # (B,)
        x = torch.cat([o, a], -1)  # (B, O + A)
        q_loss = F.mse_loss(q1(x).squeeze(-1), target) + F.mse_loss(q2(x).squeeze(-1), target)
        q_opt.zero_grad()
        q_loss.backward()
        q_opt.step()
        new_a, logp = actor(o)  # (B, A), (B,)
        xn = torch.cat([o, new_a], -1)  # (B, O + A)
        actor_loss = (alpha * logp - torch.min(q1(xn), q2(xn)).squeeze(-1)).mean()
        actor_opt.zero_grad()
        actor_loss.backward()
        actor_opt.step()
        alpha_loss = -(log_alpha * (logp.detach() + target_entropy)).mean()
        alpha_opt.zero_grad()
        alpha_loss.backward()
        alpha_opt.step()
        with torch.no_grad():
            for net, target_net in ((q1, q1_target), (q2, q2_target)):
                for p, tp in zip(net.parameters(), target_net.parameters(), strict=True):
                    tp.lerp_(p, args.tau)
        updates += 1
    env.close()
    return {"steps": args.total_steps, "updates": updates, "episodes": episodes, **last}


if __name__ == "__main__":
    main()
