"""The RL policies' own episodes on fresh scenes, as `vlc-harden`'s mined set: what SAC shows the critic.

Per task and policy (the final actors of a `vlc-bench rl` run, `random`, or the scripted `still`:
the expert, then a still arm), --scenes fresh scenes of run seed --scene-seed (30 000: never an RL run's,
the optimizer's or vlc-harden's), each played --steps steps and rendered every --frame-every steps
through the critic's render spec. An episode whose success holds (on at least --hold-share of
the steps from its first success on, and at the last step) becomes a positive of its caption; one
that never succeeds a negative (SAC's own failures, the critic's exploits among them); a success
let go is left out, since the critic's score should fall there. They join OUT/mined as
vlc-harden's searches add theirs (records `mined-positive` / `mined-negative`, the frozen tower's
features, the critic's scores), so that its retraining trains on them:

    python scripts/mine_policies.py --checkpoint models/vlc-mw50 --runs runs/rl-pilot --seeds 0 \\
        --tasks coffee-button-v3 handle-press-v3 window-close-v3 --policies still sparse dense vlc --out runs/mined-rl
    vlc-harden --checkpoint models/vlc-mw50 --data data/t10-loop --out runs/mined-rl --rounds 0 \\
        --retrain-steps 300 --round.tune captions-deep --round.gate-data data/t10-gate2 --round.caption-gate-margin 0.1

A rerun adds nothing twice: an episode already in OUT/mined (same task, policy, run seed and
scene) is skipped.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib

import numpy as np

from vlc_trainer.bench.options import UNTRAINED
from vlc_trainer.bench.replay import held_share, replay, run_dir_of, run_policy


def outcome(success: np.ndarray, hold_share: float) -> str | None:
    """(T + 1,) flags -> "positive" (a success that holds), "negative" (none) or None (one let go)."""
    share = held_share(success)
    if share is None:
        return "negative"
    return "positive" if share >= hold_share and success[-1] else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=pathlib.Path, required=True, help="the critic that will be retrained")
    parser.add_argument("--runs", type=pathlib.Path, help="a vlc-bench rl --out whose final policies play")
    parser.add_argument("--tasks", nargs="+", required=True)
    parser.add_argument("--policies", nargs="+", default=["still", "sparse", "dense", "vlc"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0], help="the RL runs' seeds whose policies play")
    parser.add_argument("--scenes", type=int, default=8, help="fresh scenes per task, policy and seed")
    parser.add_argument("--scene-seed", type=int, default=30_000)
    parser.add_argument("--steps", type=int, default=200, help="episode length (vlc-bench rl's 200)")
    parser.add_argument("--frame-every", type=int, default=4, help="render every Nth step (vlc-harden's 4)")
    parser.add_argument("--hold-share", type=float, default=0.9)
    parser.add_argument("--keep-mined", type=int, default=512, help="vlc-harden's --keep-mined")
    parser.add_argument("--out", type=pathlib.Path, required=True, help="vlc-harden's --out (OUT/mined)")
    args = parser.parse_args()
    import torch

    from vlc_client.actor.task_env import TaskEnv
    from vlc_client.reward_env import metaworld_camera
    from vlc_client.tasks import caption_of
    from vlc_service import checkpoint
    from vlc_service.episodes import FinishedEpisode
    from vlc_service.model.feature_spec import feature_spec
    from vlc_service.model.scoring import step_scores
    from vlc_trainer.harden import MINED, first_success_frame, frozen_features
    from vlc_trainer.loop.archive import EpisodeArchive
    from vlc_trainer.loop.ring import OnPolicyEpisode, record_of

    torch.set_num_threads(1)
    try:
        for task in args.tasks:
            caption_of(task)
        critic, config = checkpoint.load(args.checkpoint)
    except (ValueError, checkpoint.CheckpointError) as err:
        raise SystemExit(f"mine_policies: {err}") from None
    runs = [(t, p, s) for t in args.tasks for p in args.policies if p not in UNTRAINED for s in args.seeds]
    missing = [str(d) for d in (run_dir_of(p, t, args.runs, s) for t, p, s in runs)
               if d is None or not (d / "policy.safetensors").exists()]  # fmt: skip
    if missing:  # before anything is written
        raise SystemExit(f"mine_policies: no policy.safetensors in {missing} (--runs: a vlc-bench rl --out)")
    critic.eval()
    spec = feature_spec(critic, config.render)
    archive = EpisodeArchive(args.out / MINED, config.render, spec, args.keep_mined, created_by="vlc-harden",
                             name=MINED, resume=True)  # fmt: skip
    done = {r.source for ring in archive.kept.values() for r in ring}
    arrival = 1 + max((r.index for ring in archive.kept.values() for r in ring), default=-1)
    counts: dict[str, dict[str, int]] = {}
    for task in args.tasks:
        env = TaskEnv(task, args.scene_seed, args.steps)
        camera = metaworld_camera(env.env, config.render)
        with torch.no_grad():
            text = critic.encode_text([caption_of(task)])  # (1, D)
        try:
            for seed in args.seeds:
                for name in args.policies:
                    env.env.action_space.seed(seed)  # random's draws, the same on a rerun
                    try:
                        act = run_policy(name, task, env.env, args.runs, seed)
                    except ValueError as err:
                        raise SystemExit(f"mine_policies: {err}") from None
                    for scene in range(args.scenes):
                        source = f"mine_policies:{task}/{name}-{seed}/{args.scene_seed}/{scene}"
                        if source in done:
                            continue
                        env.set_scene(scene)
                        episode = replay(env.env, act, args.steps, keep=camera, keep_every=args.frame_every)
                        role = outcome(episode.success, args.hold_share)
                        tally = counts.setdefault(f"{task}/{name}", {"positive": 0, "negative": 0, "let go": 0})
                        tally[role or "let go"] += 1
                        if role is None:
                            continue
                        frozen = frozen_features(critic, np.stack(episode.kept))  # (F, ...) float16
                        with torch.no_grad():
                            feats = critic.frames_from_frozen(torch.from_numpy(frozen))  # (F, W)
                            scores = step_scores(critic, text, feats).float().numpy()  # (F,)
                        first = first_success_frame(episode.success, episode.kept_steps)  # -1: a negative
                        finished = FinishedEpisode("mine_policies", f"{name}-{seed}/{scene}", caption_of(task),
                                                   config.version, frozen, scores, first, spec)  # fmt: skip
                        record = dataclasses.replace(record_of(finished, arrival), policy=f"{MINED}-{role}",
                                                     source=source)  # fmt: skip
                        archive.add(OnPolicyEpisode(record, finished, arrival))
                        arrival += 1
        finally:
            camera.close()
    for key, tally in counts.items():
        print(f"| {key} | {tally['positive']} | {tally['negative']} | {tally['let go']} |", flush=True)
    print(json.dumps({"mined": archive.episodes, "out": str(args.out / MINED)}))


if __name__ == "__main__":
    main()
