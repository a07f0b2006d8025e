"""From a policy's plateau to the task: is the critic's score a way up? Handover episodes.

When a VLC + sparse run settles in a state it never leaves (window-close's variant: the arm on the
window's top rail, scored +0.41-0.48 from step 50 on), two links can fail: the critic's landscape
(a valley between the plateau and the task, so leaving costs reward before the success pays) or
exploration (the way up is there, SAC never tried it). This tells them apart. On the run's
evaluation scenes it plays the run's final policy for K steps, then hands the arm to `still`
(Meta-World's scripted expert until its success, then a still arm) for the rest of the episode;
beside each, the policy alone on the same scene. Every episode is scored by the critic as the server
does (score_t - score_0). Per handover step K:

- success: can the expert reach the task from the policy's state at all;
- the critic's return from K on (raw and discounted at the runs' SAC discount), the policy going on
  against the handover: what SAC would gain by leaving, the sparse term not counted;
- the dip: how far the score falls below its value at K before the handover's first success (or
  the episode's end): the valley the critic puts on the way.

Reading it: handovers that succeed, earn more from K on and dip little say the critic leads from
the plateau to the task, so exploration is the failing link; a deep dip, or a handover that earns
less, says the critic's landscape holds SAC where it is.

    MUJOCO_GL=egl python scripts/handover_probe.py --runs runs/rl-mined --task window-close-v3 \\
        --policy vlc --seed 0 --handover 25 50 100 --out runs/handover-mined
"""

from __future__ import annotations

import argparse
import json
import pathlib
import statistics

import numpy as np

from vlc_trainer.bench.options import rewarding_critic
from vlc_trainer.bench.probe import discount
from vlc_trainer.bench.replay import StillAfterSuccess, replay, run_policy


class Handover:
    """`policy` for the first `at` steps of an episode, then a fresh `still` (told of each success)."""

    def __init__(self, policy, at: int, task: str) -> None:
        self.policy, self.at, self.task, self.still = policy, at, task, StillAfterSuccess(task)

    def __call__(self, obs: np.ndarray, t: int) -> np.ndarray:
        if t == 0:
            self.still = StillAfterSuccess(self.task)  # a new episode: nothing succeeded yet
        return self.policy(obs, t) if t < self.at else self.still(obs, t)

    def told(self, success: bool) -> None:
        self.still.told(success)


def discounted(rewards: np.ndarray, gamma: float) -> float:
    """sum_t gamma^t r_t over (T,) rewards."""
    return float((rewards * gamma ** np.arange(len(rewards))).sum())


def from_handover(scores: np.ndarray, success: np.ndarray, at: int, gamma: float) -> dict:
    """One episode's (T + 1,) scores and success flags, seen from step `at` on."""
    rewards = scores[1:] - scores[0]  # (T,): the actor's raw VLC reward at each step
    after = rewards[at:]  # (T - at,): the rewards of steps at + 1 .. T
    first = int(np.argmax(success)) if success.any() else None  # 1-based: flag 0 is after the reset
    until = first if first is not None and first > at else len(scores) - 1
    return {
        "success": first is not None, "first_success": first,
        "score_at": round(float(scores[at] - scores[0]), 4),
        "return_after": round(float(after.sum()), 3), "discounted_after": round(discounted(after, gamma), 3),
        "dip": round(float(max(0.0, scores[at] - scores[at : until + 1].min())), 4),
        "vlc_reward": rewards.round(4).tolist(),
    }  # fmt: skip


def compare(alone: list[dict], handed: list[dict]) -> dict:
    """Per handover step: the handovers against the policy alone on the same scenes."""
    gains = [h["return_after"] - a["return_after"] for a, h in zip(alone, handed, strict=True)]
    discounted_gains = [h["discounted_after"] - a["discounted_after"] for a, h in zip(alone, handed, strict=True)]
    return {
        "episodes": len(handed), "successes": sum(h["success"] for h in handed),
        "alone_successes": sum(a["success"] for a in alone),
        "score_at": round(statistics.mean(h["score_at"] for h in handed), 3),
        "return_after_alone": round(statistics.mean(a["return_after"] for a in alone), 2),
        "return_after_handover": round(statistics.mean(h["return_after"] for h in handed), 2),
        "gain": round(statistics.mean(gains), 2), "gain_positive": sum(g > 0 for g in gains),
        "discounted_gain": round(statistics.mean(discounted_gains), 2),
        "dip_mean": round(statistics.mean(h["dip"] for h in handed), 3),
        "dip_max": round(max(h["dip"] for h in handed), 3),
        "same_start": all(abs(a["score_at"] - h["score_at"]) < 1e-3 for a, h in zip(alone, handed, strict=True)),
    }  # fmt: skip


def settings_of(runs: pathlib.Path | None) -> dict:
    """The `vlc-bench rl` settings of --runs (its results.json's config), or {} without one."""
    path = None if runs is None else runs / "results.json"
    return json.loads(path.read_text())["config"] if path is not None and path.exists() else {}


def plot(path: pathlib.Path, task: str, alone: list[dict], handovers: dict[int, list[dict]]) -> None:
    """The mean VLC reward along the episode: the policy alone and each handover."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(np.mean([e["vlc_reward"] for e in alone], axis=0), color="black", label="the policy alone")
    for at, episodes in handovers.items():
        line = ax.plot(np.mean([e["vlc_reward"] for e in episodes], axis=0), label=f"handover at {at}")
        ax.axvline(at, color=line[0].get_color(), linestyle=":", linewidth=1)
    ax.set(xlabel="step", ylabel="VLC reward (score_t - score_0)", title=f"{task}: the policy, then the expert")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=pathlib.Path, help="a vlc-bench rl --out (its policy, critic and settings)")
    parser.add_argument("--task", required=True)
    parser.add_argument("--policy", default="vlc", help="the run's reward mode (vlc, sparse, dense) or random")
    parser.add_argument("--seed", type=int, default=0, help="the run's seed: its evaluation scenes")
    parser.add_argument(
        "--critic",
        type=pathlib.Path,
        help="score with this checkpoint (default: the critic that rewarded the runs' task)",
    )
    parser.add_argument("--handover", type=int, nargs="+", default=[25, 50, 100], help="steps before the handover")
    parser.add_argument("--episodes", type=int, default=10, help="evaluation scenes (vlc-actor's 10)")
    parser.add_argument("--steps", type=int, help="episode length (default: the runs' episode_steps, else 200)")
    parser.add_argument("--out", type=pathlib.Path, help="write OUT.json and OUT.png")
    args = parser.parse_args(argv)
    settings = settings_of(args.runs)
    args.steps = args.steps or settings.get("episode_steps", 200)
    args.gamma = discount(settings)
    args.critic = args.critic or (rewarding_critic(settings, args.task) if "checkpoint" in settings else None)
    if args.critic is None:
        parser.error("no critic: give --critic, or --runs with a results.json")
    if not 0 < min(args.handover) or max(args.handover) >= args.steps:
        parser.error(f"--handover steps must lie in 1..{args.steps - 1}")
    if args.episodes < 1:
        parser.error("--episodes must be >= 1")
    return args


def main(argv: list[str] | None = None) -> dict:
    args = parse(argv)
    from vlc_client.tasks import caption_of

    try:
        caption = caption_of(args.task)
    except ValueError as err:
        raise SystemExit(f"handover_probe: {err}") from None
    import torch

    from vlc_client.actor.task_env import TaskEnv, evaluation_seed
    from vlc_client.reward_env import metaworld_camera
    from vlc_service.checkpoint import CheckpointError, load
    from vlc_service.streaming import LoadedModel

    torch.set_num_threads(1)
    try:
        model, config = load(args.critic)
    except CheckpointError as err:
        raise SystemExit(f"handover_probe: {err}") from None
    critic = LoadedModel(model, config.version, config)
    env = TaskEnv(args.task, evaluation_seed(args.seed), args.steps)
    env.env.action_space.seed(args.seed)
    try:
        policy = run_policy(args.policy, args.task, env.env, args.runs, args.seed)
    except ValueError as err:
        raise SystemExit(f"handover_probe: {err}") from None
    camera = metaworld_camera(env.env, config.render)

    def scored(act) -> tuple[np.ndarray, np.ndarray]:
        """One episode of `act` from the current scene: the critic's scores and the success flags, (T + 1,) each."""
        played = replay(env.env, act, args.steps, keep=camera)
        return critic.score_video(np.stack(played.kept), caption), played.success

    alone, handovers = {at: [] for at in args.handover}, {at: [] for at in args.handover}
    try:
        for scene in range(args.episodes):
            env.set_scene(scene)
            scores, success = scored(policy)  # the policy's own episode, seen from each handover step
            for at in args.handover:
                alone[at].append(from_handover(scores, success, at, args.gamma))
                env.set_scene(scene)
                handovers[at].append(from_handover(*scored(Handover(policy, at, args.task)), at, args.gamma))
            print(f"scene {scene + 1}/{args.episodes} scored", flush=True)
    finally:
        camera.close()
    rows = {at: compare(alone[at], handovers[at]) for at in args.handover}
    if not all(row["same_start"] for row in rows.values()):
        print("note: some handovers did not start from the policy's own state (a stochastic policy?)", flush=True)
    print(f"| handover at | success | score at K | return from K: alone | handover | gain (+ of {args.episodes}) "
          f"| discounted gain | dip mean / max |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for at, row in rows.items():
        print(f"| {at} | {row['successes']}/{row['episodes']} | {row['score_at']:+.2f} | {row['return_after_alone']:.1f} "
              f"| {row['return_after_handover']:.1f} | {row['gain']:+.1f} ({row['gain_positive']}) "
              f"| {row['discounted_gain']:+.1f} | {row['dip_mean']:.2f} / {row['dip_max']:.2f} |")  # fmt: skip
    result = {"task": args.task, "policy": args.policy, "seed": args.seed, "critic": str(args.critic),
              "steps": args.steps, "gamma": args.gamma, "rows": rows,
              "episodes": {"alone": alone[args.handover[0]], **{str(at): handovers[at] for at in args.handover}}}  # fmt: skip
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.with_suffix(".json").write_text(json.dumps(result, indent=1) + "\n")
        plot(args.out.with_suffix(".png"), args.task, alone[args.handover[0]], handovers)
    return result


if __name__ == "__main__":
    main()
