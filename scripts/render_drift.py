"""How much a critic's scores move when the same states are rendered another way.

    MUJOCO_GL=egl .venv/bin/python scripts/render_drift.py models/vlc-mw50 \
        --tasks drawer-open-v3,reach-v3 --change multisample=0

Rolls out one expert and one noisy episode (half the actions random) per task, renders every
state twice, with the checkpoint's own render spec and with that spec changed as given, and
scores both videos with the checkpoint in this process. Prints, per episode, the mean pixel
difference, the Pearson correlation of the two score curves, their mean absolute difference
over the episode's score range, and both final scores; then the medians.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import statistics

import numpy as np

from vlc_client.render_spec import RenderSpec
from vlc_client.sim.env import Scene, SceneBank, bare_env, reset_to_scene
from vlc_client.sim.render import FrameRenderer
from vlc_client.tasks import caption_of
from vlc_trainer.datagen.policies import PolicySpec, rollout


def episode(task: str, policy: PolicySpec, specs: list[RenderSpec], steps: int) -> tuple[list[np.ndarray], bool]:
    """Frames of one datagen rollout under each spec (the same states), and whether it succeeded."""
    env = bare_env(task)
    obs = reset_to_scene(env, SceneBank(), Scene.numbered(task, 0, 7))
    run = rollout(env, obs, task, policy, np.random.default_rng(0), steps, stop_on_success=False)
    videos = []
    for spec in specs:
        with FrameRenderer(env.model, spec) as renderer:
            frames = []
            for state in run.states:
                state.restore(env.model, env.data)
                frames.append(renderer.render(env.data))
        videos.append(np.stack(frames))  # (T + 1, H, W, 3)
    env.close()
    return videos, bool(run.success.any())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", type=pathlib.Path)
    parser.add_argument("--tasks", default="drawer-open-v3,reach-v3,button-press-v3,door-open-v3,window-close-v3")
    parser.add_argument("--change", default="multisample=0", help="FIELD=JSON_VALUE of the render spec")
    parser.add_argument("--steps", type=int, default=120)
    args = parser.parse_args()

    try:  # before the critic loads (seconds), so a typo is told at once
        field, value = args.change.split("=", 1)
        change = {field: json.loads(value)}
        dataclasses.replace(RenderSpec(), **change)
    except (ValueError, TypeError) as e:  # no '=', bad JSON, an unknown field or a value the spec refuses
        parser.error(f"--change {args.change!r}: {e}")

    from vlc_trainer.score.critics import LocalCritic

    critic = LocalCritic(args.checkpoint)
    other = dataclasses.replace(critic.spec, **change)
    print(f"{critic.version}: {critic.spec} vs {field}={value}")
    rows = []
    for task in args.tasks.split(","):
        for policy in (PolicySpec("expert"), PolicySpec("noisy", 0.5)):
            (own, changed), success = episode(task, policy, [critic.spec, other], args.steps)
            a, b = critic.score(own, caption_of(task)), critic.score(changed, caption_of(task))  # (T,) each
            row = {
                "task": task,
                "policy": policy.kind,
                "success": success,
                "pixel_diff": float(np.abs(own.astype(int) - changed).mean()),
                "correlation": float(np.corrcoef(a, b)[0, 1]),
                "diff_over_range": float(np.abs(a - b).mean() / (a.max() - a.min())),
                "final_own": float(a[-1]),
                "final_changed": float(b[-1]),
            }
            rows.append(row)
            print(" ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()), flush=True)
    for key in ("pixel_diff", "correlation", "diff_over_range"):
        print(f"median {key}: {statistics.median(r[key] for r in rows):.3f}")


if __name__ == "__main__":
    main()
