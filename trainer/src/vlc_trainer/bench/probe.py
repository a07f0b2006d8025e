"""`vlc-bench probe`: does the critic score the RL policies' own episodes the way the task does?

`vlc-bench rl` says whether VLC + sparse learns; when it does not, this says which link fails.
It replays the final policies of a `vlc-bench rl` output (per seed and reward mode, plus a
uniformly random policy) on each seed's evaluation scenes, renders every step through the
critic's render spec, and scores each episode in process as the server would (score_t - score_0
at every step, the actor's raw VLC reward). Per task, seed and policy:

- success rate and Meta-World dense return: what the task says of the policy; and success
  held, the share of the steps from an episode's first success on that are successes (the sparse
  term pays each of them; Meta-World's scripted expert lets go of some tasks' success at once);
- VLC return, the sum of the raw per-step VLC rewards over the episode: what the critic says;
  and held, the same with the critic's term held from the episode's first success on
  (vlc-actor --vlc-after-success hold: the critic's own successes end at their first success);
- on-policy alignment: Spearman(score, dense reward) along each episode, the offline metric of
  `vlc-eval` but on the states SAC actually visits;
- AUC: P(a successful episode's VLC return > a failed one's), pooled over the policies (the
  scripted policies' episodes left out: they are references); and with the held return;
- return scale, scored and held: the deviation vlc-actor's return scaler settles at when the
  policy's own episodes are its stream, the divisor of the critic's term (a larger one under
  hold shrinks the shaping before the first success against the success bonus).

With --seeds N each seed is probed on its own and the table adds the mean over seeds with a
95% t-interval (one value per seed: a seed is the unit RL varies over, not an episode). With
--resume the seeds OUT.json already holds are kept and only the others probed, OUT.json written
after each: seeds that finish in different sessions are probed as they come.

Reading it: if the VLC-trained policy earns a higher VLC return than the dense-trained one
while failing the task, SAC found what the critic rewards and the critic rewards the wrong
thing (alignment fails on-policy). If the successful policy earns more VLC return but the VLC
run still did not find it, the signal is right and its scale or the SAC budget is the link.

Writes OUT.json, OUT.png (mean VLC reward and dense reward along the episode per policy, over
every seed's episodes, and each episode's VLC return by outcome) and OUT-TASK-frames.png (what each policy's first episode of the first seed
looks like at a few steps, as the critic sees it: the frames behind a high score that is not a
success).
"""

from __future__ import annotations

import json
import math
import statistics
from typing import Any

import numpy as np

from vlc_client.tasks import caption_of
from vlc_trainer.bench.options import REFERENCES, UNTRAINED, ProbeBench
from vlc_trainer.bench.replay import held_share, load_policy, replay, replay_policy
from vlc_trainer.bench.results import config_json, write_json
from vlc_trainer.bench.rl import interval95
from vlc_trainer.metrics import spearman, strict_auc


def rollout(env, act, camera, steps: int) -> dict[str, Any]:
    """One episode from the env's current scene: frames (T + 1, H, W, 3), dense rewards (T,),
    success, the first step that succeeded (1-based; None if none did) and the share of the steps
    from it on that succeed (None without a success)."""
    episode = replay(env, act, steps, keep=camera)
    first = int(np.argmax(episode.success)) if episode.success.any() else None  # success: (T + 1,), 0 after reset
    share = held_share(episode.success)
    return {"frames": np.stack(episode.kept), "rewards": episode.rewards, "success": first is not None, "first": first,
            "held_share": None if share is None else round(share, 4)}  # fmt: skip


def held(vlc_rewards: np.ndarray, first: int | None) -> np.ndarray:
    """(T,) rewards with the critic's term held from step `first` (1-based) on, as vlc-actor's
    --vlc-after-success hold gives them."""
    from vlc_client.reward_env import held_after_success

    steps = np.arange(1, len(vlc_rewards) + 1)  # (T,)
    return held_after_success(vlc_rewards, steps >= (first or len(vlc_rewards) + 1))


def probe_task(bench: ProbeBench, task: str, seed: int) -> dict[str, Any]:
    """One seed's policies of `task` on that seed's evaluation scenes."""
    import torch

    from vlc_client.actor.task_env import TaskEnv, evaluation_seed
    from vlc_client.reward_env import metaworld_camera
    from vlc_service.checkpoint import load
    from vlc_service.streaming import LoadedModel

    path = bench.critic_of(task)
    model, config = load(path)
    critic = LoadedModel(model, config.version, config)
    settings = bench.rl_config()  # vlc-bench rl's results.json, read once: episode length, discount
    steps, gamma = settings["episode_steps"], discount(settings)
    env = TaskEnv(task, evaluation_seed(seed), steps)  # vlc-actor's evaluation env and scenes
    space = env.env.action_space
    space.seed(seed)
    agents = {p: load_policy(bench.run_dir(task, p, seed), env.env) for p in bench.policies if p not in UNTRAINED}
    untrained = {name: replay_policy(name, task, env.env) for name in UNTRAINED}  # random: the space seeded above
    camera = metaworld_camera(env.env, config.render)
    caption = caption_of(task)
    rows, filmstrip = {}, {}
    try:
        for policy in bench.policies:
            torch.manual_seed(seed)  # the stochastic policies' draws, the same on every run

            if policy in untrained:
                act = untrained[policy]  # the still arm is told of each step's success
            else:
                act = lambda obs, t, agent=agents[policy]: agent.act(obs, deterministic=not bench.stochastic)  # noqa: E731

            episodes = []
            for number in range(bench.episodes):
                env.set_scene(number)
                episode = rollout(env.env, act, camera, steps)
                scores = critic.score_video(episode["frames"], caption)  # (T + 1,)
                if number == 0 and seed == bench.seed:
                    shown = [t for t in bench.filmstrip_steps if t < len(episode["frames"])]
                    filmstrip[policy] = [(t, episode["frames"][t], float(scores[t] - scores[0])) for t in shown]
                vlc_rewards = scores[1:] - scores[0]  # (T,): the actor's raw reward at each step
                episodes.append({
                    "success": episode["success"], "success_held": episode["held_share"],
                    "dense_return": float(episode["rewards"].sum()),
                    "vlc_return": float(vlc_rewards.sum()), "first_success": episode["first"],
                    "vlc_return_held": float(held(vlc_rewards, episode["first"]).sum()),
                    "alignment": finite(spearman(scores[1:], episode["rewards"])),
                    "vlc_reward": vlc_rewards.round(4).tolist(),
                    "dense_reward": episode["rewards"].round(4).tolist(),
                })  # fmt: skip
            rows[policy] = summarise(episodes, gamma)
    finally:
        camera.close()
    if any(filmstrip.values()):
        plot_filmstrip(bench, task, filmstrip)
    return {"critic": path.name, "caption": caption, "policies": rows, **success_aucs(own_episodes(rows))}


def own_episodes(rows: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """The episodes the AUC pools: every policy's but the scripted ones' (references, not
    policies whose own episodes are asked about)."""
    return [e for policy, row in rows.items() if policy not in REFERENCES for e in row["episodes"]]


def success_aucs(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """P(a successful episode's VLC return > a failed one's), as scored and held, over `episodes`."""
    wins = np.asarray([e["success"] for e in episodes], bool)
    auc = {}
    for name, key in (("success_auc", "vlc_return"), ("success_auc_held", "vlc_return_held")):
        returns = np.asarray([e[key] for e in episodes])
        auc[name] = finite(strict_auc(returns[wins], returns[~wins]))
    return {**auc, "successes": int(wins.sum()), "episodes": len(wins)}


def finite(value: float) -> float | None:
    """None for NaN (no successes, a constant reward): JSON has no NaN."""
    return None if value != value else round(float(value), 4)


def discount(settings: dict[str, Any]) -> float:
    """The SAC discount of the runs probed (their results.json's config), which their return scaler used."""
    from vlc_client.actor.sac_config import SACConfig

    return settings.get("sac", {}).get("gamma", SACConfig.gamma)


def return_scale(episodes: list[dict[str, Any]], gamma: float, hold: bool) -> float:
    """The deviation vlc-actor's ReturnScaler reaches over `episodes`' critic terms, streamed in
    order (held from each first success with `hold`): what it would divide the critic's term by."""
    from vlc_client.reward_env import ReturnScaler

    scaler = ReturnScaler(gamma)
    for episode in episodes:
        raw = np.asarray(episode["vlc_reward"], np.float64)  # (T,)
        if hold:
            raw = held(raw, episode["first_success"])  # (T,)
        for t, reward in enumerate(raw):
            scaler(float(reward), terminated=t == len(raw) - 1)
    return round(math.sqrt(scaler.returns.var), 4)


def summarise(episodes: list[dict[str, Any]], gamma: float) -> dict[str, Any]:
    def mean_sd(key: str) -> list[float]:
        values = [e[key] for e in episodes if e[key] is not None]  # no alignment on a constant reward
        if not values:
            return [None, None]
        return [round(statistics.mean(values), 4), round(statistics.stdev(values) if len(values) > 1 else 0.0, 4)]

    shares = [e["success_held"] for e in episodes if e.get("success_held") is not None]  # probes before it: none
    return {
        "success": round(statistics.mean(e["success"] for e in episodes), 3),
        "success_held": round(statistics.mean(shares), 3) if shares else None,
        "dense_return": mean_sd("dense_return"), "vlc_return": mean_sd("vlc_return"),
        "vlc_return_held": mean_sd("vlc_return_held"), "alignment": mean_sd("alignment"),
        "return_scale": [return_scale(episodes, gamma, hold=False), return_scale(episodes, gamma, hold=True)],
        "episodes": episodes,
    }  # fmt: skip


def over_seeds(probes: dict[int, dict[str, Any]]) -> dict[str, Any]:
    """Per policy, each seed's mean as one value: the mean over seeds and its 95% t-interval, as
    [mean, low, high]; the AUC per seed likewise, and pooled over every seed's episodes."""

    def mean_interval(values: list[float], bounds=(-math.inf, math.inf)) -> list[float] | None:
        if not values:
            return None
        low, high = interval95(values, bounds)
        return [round(statistics.mean(values), 4), round(low, 4), round(high, 4)]

    def seed_means(policy: str, key: str) -> list[float]:
        rows = [probe["policies"][policy][key] for probe in probes.values()]
        return [row[0] for row in rows if row[0] is not None]

    policies = next(iter(probes.values()))["policies"]
    aucs = [probe["success_auc"] for probe in probes.values() if probe["success_auc"] is not None]
    aucs_held = [probe["success_auc_held"] for probe in probes.values() if probe["success_auc_held"] is not None]
    pooled_aucs = success_aucs([e for probe in probes.values() for e in own_episodes(probe["policies"])])
    return {
        "seeds": sorted(probes),
        "policies": {
            policy: {
                "success": mean_interval([probe["policies"][policy]["success"] for probe in probes.values()], (0.0, 1.0)),
                "success_held": mean_interval(
                    [p["policies"][policy]["success_held"] for p in probes.values()
                     if p["policies"][policy].get("success_held") is not None], (0.0, 1.0)),  # fmt: skip
                "dense_return": mean_interval(seed_means(policy, "dense_return")),
                "vlc_return": mean_interval(seed_means(policy, "vlc_return")),
                "vlc_return_held": mean_interval(seed_means(policy, "vlc_return_held")),
                "alignment": mean_interval(seed_means(policy, "alignment"), (-1.0, 1.0)),  # a Spearman's bounds
                "return_scale": mean_interval([p["policies"][policy]["return_scale"][0] for p in probes.values()]),
                "return_scale_held": mean_interval([p["policies"][policy]["return_scale"][1] for p in probes.values()]),
            }
            for policy in policies
        },
        "success_auc": mean_interval(aucs, (0.0, 1.0)), "success_auc_seeds": len(aucs),
        "success_auc_held": mean_interval(aucs_held, (0.0, 1.0)),
        "success_auc_pooled": pooled_aucs["success_auc"], "success_auc_held_pooled": pooled_aucs["success_auc_held"],
        "successes": pooled_aucs["successes"], "episodes": pooled_aucs["episodes"],
    }  # fmt: skip


def mean_along(episodes: list[dict[str, Any]], key: str) -> np.ndarray:
    length = min(len(e[key]) for e in episodes)
    return np.mean([e[key][:length] for e in episodes], axis=0)


def plot(bench: ProbeBench, results: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(results["tasks"])
    fig, axes = plt.subplots(3, len(tasks), figsize=(5 * len(tasks), 9.4), squeeze=False)
    jitter = np.random.default_rng(0)
    for column, task in enumerate(tasks):
        probe = results["tasks"][task]
        for x, (policy, row) in enumerate(probe["over_seeds"]["policies"].items()):
            episodes = [e for one in probe["seeds"].values() for e in one["policies"][policy]["episodes"]]
            label = f"{policy} ({row['success'][0]:.0%} success)"
            axes[0][column].plot(mean_along(episodes, "vlc_reward"), label=label)
            axes[1][column].plot(mean_along(episodes, "dense_reward"), label=label)
            # Each episode's VLC return by outcome: the AUC as points, so a critic that cannot tell shows it.
            for outcome, colour in ((True, "tab:green"), (False, "tab:red")):
                returns = [e["vlc_return"] for e in episodes if e["success"] == outcome]
                where = x + jitter.uniform(-0.25, 0.25, len(returns))
                label = ("success" if outcome else "failure") if x == 0 else None
                axes[2][column].scatter(where, returns, s=12, alpha=0.6, color=colour, label=label)
        over = probe["over_seeds"]
        auc = "n/a" if over["success_auc_pooled"] is None else f"{over['success_auc_pooled']:.2f}"
        axes[2][column].set_xticks(range(len(over["policies"])), list(over["policies"]))
        axes[2][column].set_ylabel("episode's VLC return")
        axes[2][column].set_title(f"P(success's VLC return > failure's) = {auc}", fontsize=9)
        axes[2][column].legend(fontsize=8)
        held_out = ", never saw the task" if bench.held_out(task) else ""
        axes[0][column].set_title(f"{task} ({probe['critic']}{held_out})")
        axes[0][column].set_ylabel("VLC reward score_t - score_0")
        axes[1][column].set_ylabel("Meta-World dense reward")
        axes[1][column].set_xlabel("episode step")
        axes[1][column].sharex(axes[0][column])
        for ax in axes[:, column]:
            ax.grid(alpha=0.3)
        axes[0][column].legend(fontsize=8)
    seeds = f"seed {bench.seed}" if bench.seeds == 1 else f"seeds {bench.seed}-{bench.seed_range[-1]}"
    fig.suptitle(f"Each policy's own episodes ({bench.episodes} eval scenes, mean), {seeds}", fontsize=9)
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
    columns = ("dense_return", "vlc_return", "vlc_return_held", "alignment")
    print("\n## The critic on the RL policies' own episodes: success / the share of steps after the first success "
          "that succeed / dense return / VLC return / the same held from the first success / on-policy alignment "
          "(mean ± sd over one seed's episodes)")  # fmt: skip
    print("| task (critic) | seed | policy | success | success held | dense return | VLC return | VLC return, held "
          "| alignment | return scale, scored / held |\n|---|---|---|---|---|---|---|---|---|---|")  # fmt: skip
    for task, probe in results["tasks"].items():
        for seed, one in probe["seeds"].items():
            for policy, row in one["policies"].items():
                cells = ["n/a" if row[k][0] is None else f"{row[k][0]:.2f} ± {row[k][1]:.2f}" for k in columns]
                held_share = row.get("success_held")
                cells[:0] = [f"{row['success']:.0%}", "n/a" if held_share is None else f"{held_share:.0%}"]
                cells.append("{:.2f} / {:.2f}".format(*row["return_scale"]))
                print(f"| {task} ({probe['critic']}) | {seed} | {policy} | " + " | ".join(cells) + " |")
    for task, probe in results["tasks"].items():
        for seed, one in probe["seeds"].items():
            print(f"{task}, seed {seed}: P(success's VLC return > failure's) = {two_places(one['success_auc'])}, "
                  f"held {two_places(one['success_auc_held'])} ({one['successes']} of {one['episodes']} "
                  "episodes succeed)")  # fmt: skip
    if all(len(probe["seeds"]) == 1 for probe in results["tasks"].values()):
        return
    print("\n## Over seeds: the mean of each seed's mean [95% interval over seeds]")
    print("| task | policy | success | success held | dense return | VLC return | VLC return, held | alignment "
          "| return scale | return scale, held |\n|---|---|---|---|---|---|---|---|---|---|")  # fmt: skip
    for task, probe in results["tasks"].items():
        for policy, row in probe["over_seeds"]["policies"].items():
            scales = ("return_scale", "return_scale_held")
            cells = [bracketed(row["success"], ".0%"), bracketed(row.get("success_held"), ".0%")]
            cells += [bracketed(row[k], ".2f") for k in columns + scales]
            print(f"| {task} | {policy} | " + " | ".join(cells) + " |")
    for task, probe in results["tasks"].items():
        over = probe["over_seeds"]
        print(f"{task}: P(success's VLC return > failure's) per seed {bracketed(over['success_auc'], '.2f')}, "
              f"held {bracketed(over['success_auc_held'], '.2f')} ({over['success_auc_seeds']} seeds with both "
              f"outcomes); pooled {two_places(over['success_auc_pooled'])}, held "
              f"{two_places(over['success_auc_held_pooled'])} ({over['successes']} of {over['episodes']} "
              "episodes succeed)")  # fmt: skip


def two_places(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.2f}"


def bracketed(cell: list[float] | None, spec: str) -> str:
    """[mean, low, high] as 'mean [low, high]'."""
    if cell is None:
        return "n/a"
    mean, low, high = (format(value, spec) for value in cell)
    return f"{mean} [{low}, {high}]"


def run(bench: ProbeBench) -> dict[str, Any]:
    import torch

    torch.set_num_threads(bench.threads)
    if bench.report_only:
        return report_again(bench)
    results = {"tasks": {}, **(bench.previous() or {}), "config": config_json(bench)}  # --resume: the seeds kept
    for task in bench.tasks:
        per_seed = {int(s): probe for s, probe in results["tasks"].get(task, {}).get("seeds", {}).items()}
        for seed in bench.seed_range:
            if seed in per_seed:
                print(f"  kept {task}, seed {seed} (--resume)", flush=True)
                continue
            print(f"  probing {task}, seed {seed}", flush=True)
            per_seed[seed] = probe_task(bench, task, seed)
            results["tasks"][task] = over_task(per_seed)
            write_json(bench.out_stem.with_suffix(".json"), results)  # each seed as it is done
        results["tasks"][task] = over_task(per_seed)
    write_report(bench, results)
    return results


def over_task(per_seed: dict[int, dict[str, Any]]) -> dict[str, Any]:
    """One task's entry of OUT.json: its critic, every seed's probe in seed order, and the summary over them."""
    per_seed = dict(sorted(per_seed.items()))
    return {"critic": next(iter(per_seed.values()))["critic"], "seeds": {str(s): p for s, p in per_seed.items()},
            "over_seeds": over_seeds(per_seed)}  # fmt: skip


def report_again(bench: ProbeBench) -> dict[str, Any]:
    """--report-only: every summary, table and the figure again from OUT.json's episodes."""
    path = bench.out_stem.with_suffix(".json")
    results, gamma = json.loads(path.read_text()), discount(bench.rl_config())
    for probe in results["tasks"].values():
        per_seed = {}
        for seed, one in probe["seeds"].items():
            try:
                rows = {policy: summarise(row["episodes"], gamma) for policy, row in one["policies"].items()}
            except KeyError as err:
                raise ValueError(
                    f"{path}: written by an older vlc-bench probe (no {err} per episode); probe again"
                ) from None
            per_seed[int(seed)] = {**one, "policies": rows, **success_aucs(own_episodes(rows))}
        probe["seeds"] = {str(s): one for s, one in per_seed.items()}
        probe["over_seeds"] = over_seeds(per_seed)
    write_report(bench, results)
    return results


def write_report(bench: ProbeBench, results: dict[str, Any]) -> None:
    stem = bench.out_stem
    stem.parent.mkdir(parents=True, exist_ok=True)
    write_json(stem.with_suffix(".json"), results)
    plot(bench, results)
    print_table(results)
    print(f"figure: {stem.with_suffix('.png')}; episodes: {stem.with_suffix('.json')}")
