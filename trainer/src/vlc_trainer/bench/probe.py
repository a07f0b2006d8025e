"""`vlc-bench probe`: does the critic score the RL policies' own episodes the way the task does?

`vlc-bench rl` says whether VLC + sparse learns; when it does not, this says which link fails.
It replays the final policies of a `vlc-bench rl` output (one seed; per reward mode, plus a
uniformly random policy) on the evaluation scenes, renders every step through the critic's
render spec, and scores each episode in process as the server would (score_t - score_0 at
every step, the actor's raw VLC reward). Per task and policy:

- success rate and Meta-World dense return: what the task says of the policy;
- VLC return, the sum of the raw per-step VLC rewards over the episode: what the critic says;
- on-policy alignment: Spearman(score, dense reward) along each episode, the offline metric of
  `vlc-eval` but on the states SAC actually visits;
- AUC: P(a successful episode's VLC return > a failed one's), pooled over the policies.

Reading it: if the VLC-trained policy earns a higher VLC return than the dense-trained one
while failing the task, SAC found what the critic rewards and the critic rewards the wrong
thing (alignment fails on-policy). If the successful policy earns more VLC return but the VLC
run still did not find it, the signal is right and its scale or the SAC budget is the link.

Writes OUT.json, OUT.png (mean VLC reward and dense reward along the episode per policy) and
OUT-TASK-frames.png (what each policy's first episode looks like at a few steps, as the critic
sees it: the frames behind a high score that is not a success).
"""

from __future__ import annotations

import json
import pathlib
import statistics
from typing import Any

import numpy as np

from vlc_client.tasks import caption_of
from vlc_trainer.bench.options import ProbeBench
from vlc_trainer.bench.results import config_json, write_json


def load_policy(run_dir: pathlib.Path, env) -> Any:
    """The actor of a finished vlc-actor run, as an SAC agent (only its actor is loaded)."""
    from safetensors.torch import load_file

    from vlc_client.actor.sac import SAC, SACConfig

    args = json.loads((run_dir / "policy.json").read_text())["args"]
    space = env.action_space
    config = SACConfig(hidden=tuple(args["sac"]["hidden"]))
    agent = SAC(env.observation_space.shape[0], space.shape[0], space.low, space.high, config, seed=0)
    tensors = load_file(str(run_dir / "policy.safetensors"))
    agent.actor.load_state_dict({k.removeprefix("actor."): v for k, v in tensors.items() if k.startswith("actor.")})
    return agent


def rollout(env, act, camera, steps: int) -> dict[str, Any]:
    """One episode from the env's current scene: frames (T + 1, H, W, 3), dense rewards (T,), success."""
    from vlc_client.sim.rollout import play

    obs, _ = env.reset()
    episode = play(env, obs, lambda obs, t: act(obs), steps, keep=camera, stop_on_end=True)
    return {"frames": np.stack(episode.kept), "rewards": episode.rewards, "success": bool(episode.success.any())}


def probe_task(bench: ProbeBench, task: str) -> dict[str, Any]:
    import torch

    from vlc_client.actor.task_env import TaskEnv, evaluation_seed
    from vlc_client.reward_env import metaworld_camera
    from vlc_service.checkpoint import load
    from vlc_service.streaming import LoadedModel
    from vlc_trainer.metrics import spearman, strict_auc

    path = bench.critic_of(task)
    model, config = load(path)
    critic = LoadedModel(model, config.version, config)
    steps = bench.rl_config()["episode_steps"]
    env = TaskEnv(task, evaluation_seed(bench.seed), steps)  # vlc-actor's evaluation env and scenes
    space = env.env.action_space
    space.seed(bench.seed)
    agents = {p: load_policy(bench.run_dir(task, p), env.env) for p in bench.policies if p != "random"}
    camera = metaworld_camera(env.env, config.render)
    caption = caption_of(task)
    rows, pooled, filmstrip = {}, {"success": [], "vlc_return": []}, {}
    try:
        for policy in bench.policies:
            torch.manual_seed(bench.seed)  # the stochastic policies' draws, the same on every run

            def act(obs, policy=policy):
                if policy == "random":
                    return space.sample()
                return agents[policy].act(obs, deterministic=not bench.stochastic)

            episodes = []
            for number in range(bench.episodes):
                env.set_scene(number)
                episode = rollout(env.env, act, camera, steps)
                scores = critic.score_video(episode["frames"], caption)  # (T + 1,)
                if number == 0:
                    shown = [t for t in bench.filmstrip_steps if t < len(episode["frames"])]
                    filmstrip[policy] = [(t, episode["frames"][t], float(scores[t] - scores[0])) for t in shown]
                vlc_rewards = scores[1:] - scores[0]  # (T,): the actor's raw reward at each step
                episodes.append({
                    "success": episode["success"],
                    "dense_return": float(episode["rewards"].sum()),
                    "vlc_return": float(vlc_rewards.sum()),
                    "alignment": finite(spearman(scores[1:], episode["rewards"])),
                    "vlc_reward": vlc_rewards.round(4).tolist(),
                    "dense_reward": episode["rewards"].round(4).tolist(),
                })  # fmt: skip
            rows[policy] = summarise(episodes)
            pooled["success"] += [e["success"] for e in episodes]
            pooled["vlc_return"] += [e["vlc_return"] for e in episodes]
    finally:
        camera.close()
    if any(filmstrip.values()):
        plot_filmstrip(bench, task, filmstrip)
    returns, wins = np.asarray(pooled["vlc_return"]), np.asarray(pooled["success"], bool)
    return {
        "critic": path.name, "caption": caption, "policies": rows,
        "success_auc": finite(strict_auc(returns[wins], returns[~wins])), "successes": int(wins.sum()), "episodes": len(wins),
    }  # fmt: skip


def finite(value: float) -> float | None:
    """None for NaN (no successes, a constant reward): JSON has no NaN."""
    return None if value != value else round(float(value), 4)


def summarise(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    def mean_sd(key: str) -> list[float]:
        values = [e[key] for e in episodes if e[key] is not None]  # no alignment on a constant reward
        if not values:
            return [None, None]
        return [round(statistics.mean(values), 4), round(statistics.stdev(values) if len(values) > 1 else 0.0, 4)]

    return {
        "success": round(statistics.mean(e["success"] for e in episodes), 3),
        "dense_return": mean_sd("dense_return"), "vlc_return": mean_sd("vlc_return"), "alignment": mean_sd("alignment"),
        "episodes": episodes,
    }  # fmt: skip


def mean_along(episodes: list[dict[str, Any]], key: str) -> np.ndarray:
    length = min(len(e[key]) for e in episodes)
    return np.mean([e[key][:length] for e in episodes], axis=0)


def plot(bench: ProbeBench, results: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(results["tasks"])
    fig, axes = plt.subplots(2, len(tasks), figsize=(5 * len(tasks), 6.4), squeeze=False, sharex=True)
    for column, task in enumerate(tasks):
        probe = results["tasks"][task]
        for policy, row in probe["policies"].items():
            label = f"{policy} ({row['success']:.0%} success)"
            axes[0][column].plot(mean_along(row["episodes"], "vlc_reward"), label=label)
            axes[1][column].plot(mean_along(row["episodes"], "dense_reward"), label=label)
        held_out = ", never saw the task" if bench.held_out(task) else ""
        axes[0][column].set_title(f"{task} ({probe['critic']}{held_out})")
        axes[0][column].set_ylabel("VLC reward score_t - score_0")
        axes[1][column].set_ylabel("Meta-World dense reward")
        axes[1][column].set_xlabel("episode step")
        for ax in axes[:, column]:
            ax.grid(alpha=0.3)
        axes[0][column].legend(fontsize=8)
    fig.suptitle(f"Each policy's own episodes ({bench.episodes} eval scenes, mean), seed {bench.seed}")
    fig.tight_layout()
    fig.savefig(bench.out_stem.with_suffix(".png"), dpi=110)
    plt.close(fig)


def plot_filmstrip(bench: ProbeBench, task: str, filmstrip: dict[str, list]) -> None:
    """One row per policy: its first episode's frames at --filmstrip-steps, with score_t - score_0."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    columns = max(len(row) for row in filmstrip.values())
    fig, axes = plt.subplots(len(filmstrip), columns, figsize=(1.7 * columns, 1.9 * len(filmstrip)), squeeze=False)
    for r, (policy, row) in enumerate(filmstrip.items()):
        for c in range(columns):
            ax = axes[r][c]
            ax.set_xticks([])
            ax.set_yticks([])
            if c < len(row):
                step, frame, reward = row[c]
                ax.imshow(frame)
                ax.set_title(f"t={step}: {reward:+.2f}", fontsize=8)
            if c == 0:
                ax.set_ylabel(policy)
    fig.suptitle(f"{task}: each policy's first episode, score_t - score_0 above each frame", fontsize=9)
    fig.tight_layout()
    stem = bench.out_stem
    fig.savefig(stem.with_name(f"{stem.name}-{task}-frames.png"), dpi=72)  # 96 px frames: more dpi only upsamples
    plt.close(fig)


def print_table(results: dict[str, Any]) -> None:
    print("\n## The critic on the RL policies' own episodes: success / dense return / VLC return / "
          "on-policy alignment (mean ± sd over episodes)")  # fmt: skip
    print("| task (critic) | policy | success | dense return | VLC return | alignment |")
    print("|---|---|---|---|---|---|")
    for task, probe in results["tasks"].items():
        for policy, row in probe["policies"].items():
            cells = [
                "n/a" if row[k][0] is None else f"{row[k][0]:.2f} ± {row[k][1]:.2f}"
                for k in ("dense_return", "vlc_return", "alignment")
            ]
            print(f"| {task} ({probe['critic']}) | {policy} | {row['success']:.0%} | " + " | ".join(cells) + " |")
    for task, probe in results["tasks"].items():
        auc = "n/a" if probe["success_auc"] is None else f"{probe['success_auc']:.2f}"
        print(f"{task}: P(success's VLC return > failure's) = {auc} "
              f"({probe['successes']} of {probe['episodes']} episodes succeed)")  # fmt: skip


def run(bench: ProbeBench) -> dict[str, Any]:
    import torch

    torch.set_num_threads(bench.threads)
    results = {"config": config_json(bench), "tasks": {}}
    for task in bench.tasks:
        print(f"  probing {task}", flush=True)
        results["tasks"][task] = probe_task(bench, task)
    stem = bench.out_stem
    stem.parent.mkdir(parents=True, exist_ok=True)
    write_json(stem.with_suffix(".json"), results)
    plot(bench, results)
    print_table(results)
    print(f"figure: {stem.with_suffix('.png')}; episodes: {stem.with_suffix('.json')}")
    return results
