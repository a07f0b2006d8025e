"""`vlc-harden`'s rounds (options and the whole story: harden_cli.py).

A round: serve the current critic, search each mining task's fresh scenes against it
(`search.PairSearch`), play again what is to be mined with its frames, turn those frames into
the frozen tower's features in this process, and hand the mined episodes to the closed loop's
`RoundTrainer`, whose gate decides whether the round's weights are kept and served next.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import statistics
import time
from typing import Any

import numpy as np
import torch

from vlc_client.sim.env import Scene
from vlc_client.tasks import caption_of
from vlc_service import checkpoint
from vlc_service.episodes import FinishedEpisode
from vlc_service.model.feature_spec import feature_spec
from vlc_trainer import loop_cli
from vlc_trainer.data import DatasetError
from vlc_trainer.harden_cli import Args
from vlc_trainer.loop.archive import EpisodeArchive
from vlc_trainer.loop.caption_tuning import gate_record
from vlc_trainer.loop.main import RoundLog
from vlc_trainer.loop.main import round_trainer as loop_trainer
from vlc_trainer.loop.ring import OnPolicyEpisode, record_of
from vlc_trainer.loop.rounds import RoundTrainer, model_scores, returns_of
from vlc_trainer.search.rollouts import RolloutJob
from vlc_trainer.search.search import PairSearch, SearchSettings
from vlc_trainer.search.served import ServedSearch

MINED = "mined"
RETRAINED = "retrained"


def loop_args(args: Args) -> loop_cli.Args:
    """The closed loop's settings for the same training: its round trainer and offline data read them."""
    return loop_cli.Args(checkpoint=args.checkpoint, data=args.data, out=args.out, tasks=args.tasks, seed=args.seed,
                         threads=args.threads, progress=args.progress, **dataclasses.asdict(args.round))  # fmt: skip


def first_success_frame(success: np.ndarray, frame_steps: np.ndarray) -> int:
    """(T + 1,) success flags, (F,) rendered steps -> the first rendered frame at or after the first
    success step (-1: no step succeeded)."""
    if not success.any():
        return -1
    step = int(np.argmax(success))
    return int(np.searchsorted(frame_steps, step))  # a success after the last frame: its index


@torch.no_grad()
def frozen_features(critic, frames: np.ndarray, chunk: int = 64) -> np.ndarray:
    """uint8 frames (F, H, W, 3) -> the frozen tower's features (F, ...) float16, as a server keeps them."""
    parts = [critic.encode_frozen(torch.from_numpy(frames[i : i + chunk])) for i in range(0, len(frames), chunk)]
    return torch.cat(parts).half().cpu().numpy()  # (F, ...)


def mining_jobs(pair: dict[str, Any]) -> list[tuple[str, RolloutJob]]:
    """(role, job) for each episode a searched pair gives: its negatives, its positives, and the
    expert when it succeeds (a positive of the same scene)."""
    scene = Scene(**pair["scene"])
    jobs = [(role, RolloutJob(pair["task"], scene, np.asarray(plan), frames=True))
            for role, plans in (("negative", pair["mined"]["negatives"]), ("positive", pair["mined"]["positives"]))
            for plan in plans]  # fmt: skip
    if pair["expert"]["success"]:
        jobs.append(("expert", RolloutJob(pair["task"], scene, None, frames=True)))
    return jobs


def search_figures(pairs: list[dict[str, Any]], plans: int) -> dict[str, Any]:
    """A round's search on its own scenes: success at the critic's optimum where dense's succeeds,
    the share of pairs whose expert beats every non-solution found, the median exploit ratio."""
    rows = [p["budgets"][str(plans)] for p in pairs]
    solvable = [r for r in rows if "dense" in r and r["dense"]["success"]]
    below = [r["exploit_below_1"] for r in rows if r.get("exploit_below_1") is not None]
    ratios = [r["exploit_ratio"] for r in rows if r.get("exploit_ratio") is not None]
    return {
        "pairs": len(rows), "solvable_pairs": len(solvable),
        "success_at_optimum": statistics.mean(r["critic"]["success"] for r in solvable) if solvable else None,
        "exploit_below_1": statistics.mean(below) if below else None,
        "exploit_ratio_median": statistics.median(ratios) if ratios else None,
    }  # fmt: skip


def after_training(critic, new: list[OnPolicyEpisode], roles: list[tuple[str, str]]) -> dict[str, Any]:
    """On the round's own mined episodes, under the new weights: the share of negatives still
    above their scene's expert (1.0 before the round, by construction)."""
    returns = [returns_of(s) for s in model_scores(critic, new)]
    expert = {scene: r for (role, scene), r in zip(roles, returns, strict=True) if role == "expert"}
    above = [r > expert[scene] for (role, scene), r in zip(roles, returns, strict=True)
             if role == "negative" and scene in expert]  # fmt: skip
    return {"negatives_above_expert_after": statistics.mean(above) if above else None}


def search_key(args: Args) -> dict[str, Any]:
    """The settings a pair's search depends on: a rerun reuses a searched pair only if they match."""
    names = ("objectives", "segments", "hold", "population", "generations", "sigma", "seed", "frame_every",
             "keep_plans")  # fmt: skip
    fields = dataclasses.asdict(args.search) | {"objectives": list(args.objectives), "seed": args.seed,
                                                "keep_plans": args.keep_plans}  # fmt: skip
    key = {name: fields[name] for name in names}
    if args.negatives_above != "expert":  # what a pair mined depends on it; older pairs were mined above the expert
        key["negatives_above"] = args.negatives_above
    if args.search.plan_space != "held":  # a pair searched before waypoints held its actions and names no plan space
        key["plan_space"] = args.search.plan_space
    return key


def searched_pairs(path, round_: int, version: str, key: dict[str, Any]) -> dict[tuple[str, int, int], dict[str, Any]]:
    """The pairs round `round_` already searched against `version` with the settings `key`, by
    (task, MT1 seed, index); a line written before pairs carried their settings counts as matching."""
    found = {}
    for line in path.read_text().splitlines() if path.exists() else []:
        try:
            pair = json.loads(line)
        except ValueError:  # a line torn by a stop
            continue
        if pair["round"] == round_ and pair["model_version"] == version and pair.get("search", key) == key:
            found[(pair["task"], pair["scene"]["mt1_seed"], pair["scene"]["index"])] = pair
    return found


class HardenLog(RoundLog):
    """OUT/rounds.jsonl (read back on a rerun, appended to after each round) and the Rerun view
    when asked, which a rerun starts with the earlier rounds' entries."""

    def __init__(self, out, rerun: str | None = None) -> None:
        super().__init__(out, rerun, "vlc-harden")
        self.entries = [json.loads(line) for line in self.path.read_text().splitlines()] if self.path.exists() else []
        for entry in self.entries:
            self.to_rerun(entry)

    def write(self, entry: dict[str, Any]) -> None:
        super().write(entry)
        self.entries.append(entry)

    @property
    def finished_rounds(self) -> int:
        return max((e["round"] for e in self.entries), default=0)

    def last_published(self):
        published = [e for e in self.entries if e.get("published")]
        return published[-1]["published"] if published else None


def plot_rounds(entries: list[dict[str, Any]], path) -> None:
    """OUT/rounds.png: each round's search on its fresh scenes, the mined counts and the gate's R@1."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rounds = [e for e in entries if e["round"] >= 1]
    if not rounds:
        return
    x = [e["round"] for e in rounds]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.2))
    for key, label in (("success_at_optimum", "success at the critic's optimum (dense succeeds)"),
                       ("exploit_below_1", "exploit ratio < 1 (pairs)")):  # fmt: skip
        axes[0].plot(x, [np.nan if e.get(key) is None else e[key] for e in rounds], "o-", label=label)
    axes[0].set_ylim(-0.05, 1.05)
    axes[0].set_title("the round's search, before its training", fontsize=9)
    axes[0].legend(fontsize=7)
    for key in ("mined_negatives", "mined_positives", "mined_experts"):
        axes[1].plot(x, [e.get(key, 0) for e in rounds], "o-", label=key.removeprefix("mined_"))
    axes[1].set_title("mined this round", fontsize=9)
    axes[1].legend(fontsize=7)
    axes[2].plot(x, [e.get("val_r1", np.nan) for e in rounds], "o-", label="offline validation R@1")
    axes[2].axhline(entries[0]["val_r1"], color="gray", ls="--", label="the starting critic's")
    kept = [e for e in rounds if e.get("gate_passed")]
    axes[2].plot([e["round"] for e in kept], [e["val_r1"] for e in kept], "g^", label="kept (gate passed)")
    axes[2].set_title("the gate", fontsize=9)
    axes[2].legend(fontsize=7)
    for ax in axes:
        ax.set_xlabel("round")
        ax.set_xticks(x)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def search_and_mine(args: Args, round_: int, serving, search: SearchSettings, critic, spec,
                    archive: EpisodeArchive) -> tuple[list[dict[str, Any]], list[OnPolicyEpisode], list[tuple[str, str]], str]:  # fmt: skip
    """One round's searches on its fresh mining scenes against the served critic (reusing those a
    cut-short run already made), and what they mined, played again with frames and added to
    `archive`: (the searched pairs, the new episodes, each one's (role, scene), the served version)."""
    numbers = range((round_ - 1) * args.scenes_per_round, round_ * args.scenes_per_round)
    scenes = [Scene.numbered(task, args.scene_seed, n) for task in args.mine_tasks for n in numbers]
    mark = f"vlc-harden:round-{round_}/"
    archive.drop(lambda record: record.source.startswith(mark))  # a round cut short mines again
    pairs = []
    with ServedSearch(serving, args.search) as served:
        key = search_key(args)
        searched = searched_pairs(args.out / "pairs.jsonl", round_, served.version, key)
        for scene in scenes:
            pair = searched.get((scene.task, scene.mt1_seed, scene.index))
            if pair is None:  # not searched yet against this critic (a round cut short keeps its searches)
                pair = PairSearch(served.pool, scene.task, scene, search).run(
                    args.objectives, args.keep_plans, args.negatives_above
                )
                pair |= {"round": round_, "model_version": served.version, "search": key}
                with open(args.out / "pairs.jsonl", "a") as f:
                    f.write(json.dumps(pair) + "\n")
            pairs.append(pair)
            print(f"vlc-harden: round {round_}, {scene.task} scene {scene.mt1_seed}/{scene.index}: "
                  f"{len(pair['mined']['negatives'])} exploits, {len(pair['mined']['positives'])} successes", flush=True)  # fmt: skip
        roles_jobs = [(role, f"{p['task']}/{p['scene']['mt1_seed']}/{p['scene']['index']}", job)
                      for p in pairs for role, job in mining_jobs(p)]  # fmt: skip
        rollouts = served.pool.run([job for _, _, job in roles_jobs])
        version = served.version
    new, roles = [], []
    arrival = 1 + max((r.index for ring in archive.kept.values() for r in ring), default=-1)
    for (role, scene_key, job), rollout in zip(roles_jobs, rollouts, strict=True):
        episode = FinishedEpisode("vlc-harden", f"round-{round_}/{scene_key}/{role}-{len(new)}", caption_of(job.task),
                                  version, frozen_features(critic, rollout.frames), rollout.scores,
                                  first_success_frame(rollout.success, rollout.frame_steps), spec)  # fmt: skip
        record = dataclasses.replace(record_of(episode, arrival), policy=f"{MINED}-{role}",
                                     source=f"vlc-harden:round-{round_}/{scene_key}/{role}")  # fmt: skip
        kept = OnPolicyEpisode(record, episode, arrival)
        archive.add(kept)
        arrival += 1
        new.append(kept)
        roles.append((role, scene_key))
    return pairs, new, roles, version


def round_trainer(args: Args) -> tuple[RoundTrainer, checkpoint.CheckpointConfig, EpisodeArchive]:
    """The checkpoint's critic in the closed loop's round trainer (its offline data and gate read),
    its config, and the run's mined set (OUT/mined, resumed)."""
    trainer, config = loop_trainer(loop_args(args), "hardening")
    spec = feature_spec(trainer.critic, config.render)
    archive = EpisodeArchive(args.out / MINED, config.render, spec, args.keep_mined, created_by="vlc-harden",
                             name=MINED, resume=True)  # fmt: skip
    return trainer, config, archive


def found_wrong(args: Args, mined: list[OnPolicyEpisode]) -> set[str] | None:
    """--tune-mined-successes: the captions with a mined non-solution or a mined success (the
    searches' finds, not the experts'); otherwise None: the round's own rule (a failure)."""
    if not args.tune_mined_successes:
        return None
    return {e.record.caption for e in mined if e.record.policy in (f"{MINED}-negative", f"{MINED}-positive")}


def retrain(args: Args, out=None, record=None) -> dict[str, Any]:
    """The starting checkpoint trained once on every episode OUT/mined holds, for --retrain-steps
    with --round's recipe, gated like a round: saved to `out` (OUT/retrained) if it passes; its
    entry to `record` (OUT/retrained.json) either way."""
    out = out or args.out / RETRAINED
    record = record or out.with_suffix(".json")
    settings = json.loads(
        json.dumps(
            dataclasses.asdict(args.round)
            | {"steps_per_round": args.retrain_steps}
            | ({"tune_mined_successes": True} if args.tune_mined_successes else {}),
            default=str,
        )  # fmt: skip
    )
    trainer, config, archive = round_trainer(
        dataclasses.replace(args, round=dataclasses.replace(args.round, steps_per_round=args.retrain_steps)))  # fmt: skip
    mined = archive.load()
    if not mined:
        raise DatasetError(f"{archive.root} holds no mined episodes: run the rounds first")
    done = json.loads(record.read_text()) if record.exists() else {}
    if (done.get("settings"), done.get("from"), done.get("mined")) == (settings, config.version, len(mined)):
        return done  # this retraining is finished: same recipe, same start, same mined set
    started = time.perf_counter()
    entry, _ = trainer.run(mined, mined, wrong=found_wrong(args, mined))
    entry = {"from": config.version, "mined": len(mined), **entry, "reference": trainer.reference}
    if entry["gate_passed"]:
        loop = {"from": config.version, "by": "vlc-harden --retrain-steps", "mined": len(mined)}
        if "captions_reverted" in entry:
            loop |= gate_record(args.round.caption_gate_margin, entry["captions_reverted"])
        extra = {"render": config.render, "tasks": list(config.tasks), "captions": list(config.captions),
                 "selected": config.selected if args.round.tune != "all" else None, "loop": loop}  # fmt: skip
        entry["version"] = checkpoint.save(out, trainer.critic, extra=extra)
    entry |= {"retrain_s": round(time.perf_counter() - started, 1), "settings": settings, "time": time.time()}
    record.parent.mkdir(parents=True, exist_ok=True)
    record.write_text(json.dumps(entry, indent=2, default=str) + "\n")
    figures = {k: v for k, v in entry.items() if not isinstance(v, dict)}
    print(f"vlc-harden: retrained: {json.dumps(figures)}", flush=True)
    return entry


def main(args: Args) -> dict[str, Any]:
    log = HardenLog(args.out, args.rerun)
    try:
        if log.finished_rounds >= args.rounds:  # (--rounds 0: nothing searched, OUT/mined as it is)
            # Every round is done: only the retraining runs (it may tune otherwise: --retrain-steps with
            # another --round.tune), with nothing loaded before it, so that it trains as it would alone
            # (a first load of the text encoder draws from torch's generator, a later one does not).
            serving = args.out / log.last_published() if log.last_published() else args.checkpoint
        else:
            serving = run_rounds(args, log)
    finally:
        log.close()  # flushes a saved Rerun recording
    summary = {"rounds": log.finished_rounds, "serving": str(serving), "out": str(args.out)}
    if args.retrain_steps:
        retrained = retrain(args)
        summary["retrained"] = str(args.out / RETRAINED) if retrained["gate_passed"] else None
    print(json.dumps(summary))
    return summary


def run_rounds(args: Args, log: HardenLog):
    """The rounds not yet in `log`, from the last kept round's weights; the checkpoint served last."""
    trainer, config, archive = round_trainer(args)
    critic, spec = trainer.critic, archive.spec
    if not log.entries:
        log.write({"round": 0, "version": config.version, **trainer.reference, "time": time.time()})
    serving = args.checkpoint
    if log.last_published():  # a rerun: go on from the last kept round's weights
        serving = args.out / log.last_published()
        critic.load_state_dict(checkpoint.load(serving)[0].state_dict())
        trainer.published_state = copy.deepcopy(critic.state_dict())
    search = args.search.settings((args.search.generations,), args.seed)
    for round_ in range(log.finished_rounds + 1, args.rounds + 1):
        started = time.perf_counter()
        pairs, new, roles, version = search_and_mine(args, round_, serving, search, critic, spec, archive)
        played = [role for role, _ in roles]
        # the earlier rounds' episodes, read back from disk
        earlier = [e for e in archive.load() if not new or e.arrival < new[0].arrival]
        mined = earlier + new
        entry: dict[str, Any] = {
            "round": round_,
            "served": version,
            **search_figures(pairs, search.plans(search.generations)),
        }
        entry |= {"mined_negatives": played.count("negative"), "mined_positives": played.count("positive"),
                  "mined_experts": played.count("expert"), "mined_total": len(mined)}  # fmt: skip
        if new:
            trained, _ = trainer.run(mined, new, wrong=found_wrong(args, mined))
            entry |= trained | after_training(trainer.critic, new, roles)
        else:
            entry |= {"gate_passed": False, "note": "nothing mined"}
        if entry["gate_passed"]:
            directory = args.out / "published" / f"round-{round_:04d}"
            loop = {"round": round_, "from": config.version, "by": "vlc-harden"}
            if "captions_reverted" in entry:  # the round's per-caption gate, recorded as caption_gate.py does
                loop |= gate_record(args.round.caption_gate_margin, entry["captions_reverted"])
            # Tuning only captions leaves the start's weights, whose selected step still describes them.
            selected = config.selected if args.round.tune != "all" else None
            extra = {"render": config.render, "tasks": list(config.tasks), "captions": list(config.captions),
                     "selected": selected, "loop": loop}  # fmt: skip
            entry["version"] = checkpoint.save(directory, trainer.critic, extra=extra)
            entry["published"] = str(directory.relative_to(args.out))
            serving = directory
        entry |= {"round_s": round(time.perf_counter() - started, 1), "time": time.time()}
        log.write(entry)
        plot_rounds(log.entries, args.out / "rounds.png")
    return serving
