"""`vlc-bench datagen`: data-generation throughput with 1 and 2 workers, and what it projects.

Three measurements, each a median over repeats in the same run:
1. the cost of one frame (shadows/reflections on vs off, multisampling off) and of one physics step;
2. the real `vlc-datagen` on a fixed workload with each worker count: episodes/min, frames/s
   (and with multisampling off, the largest worker count);
3. a projection of the paper's MW50 recipe (40 expert + 32 noisy episodes per task) from one
   expert and one noisy episode of every task: mean frames per episode of each policy, over
   the frames/s measured with the largest worker count.
"""

from __future__ import annotations

import dataclasses
import pathlib
import statistics
import tempfile
import time
from typing import Any

import numpy as np

from vlc_client.render_spec import DEFAULT_MULTISAMPLE
from vlc_client.sim.env import Scene, SceneBank, bare_env, reset_to_scene
from vlc_client.sim.render import FrameRenderer, RenderSpec
from vlc_trainer.bench.options import DatagenBench
from vlc_trainer.bench.results import write_json
from vlc_trainer.datagen import cli as datagen


def frame_and_step_costs(repeats: int) -> dict[str, float]:
    """Median ms per frame (by resolution and shadows) and per physics step."""
    env = bare_env("drawer-open-v3")
    obs = reset_to_scene(env, SceneBank(), Scene.numbered("drawer-open-v3", 0, 0))
    out: dict[str, float] = {}
    variants = {
        "fast": RenderSpec(),
        "shadows": RenderSpec(shadows=True, reflections=True),
        "msaa0": RenderSpec(multisample=0),
    }
    for size in (96, 224):
        for name, variant in variants.items():
            spec = dataclasses.replace(variant, width=size, height=size)
            with FrameRenderer(env.model, spec) as renderer:
                renderer.render(env.data)  # warm-up
                times = []
                for _ in range(repeats):
                    start = time.perf_counter()
                    for _ in range(20):
                        renderer.render(env.data)
                    times.append((time.perf_counter() - start) / 20 * 1e3)
            out[f"render_ms_{size}px_{name}"] = round(statistics.median(times), 2)
    rng, times = np.random.default_rng(0), []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(200):
            obs, *_ = env.step(rng.uniform(-1, 1, 4))
            if env.curr_path_length >= env.max_path_length:
                env.reset()
        times.append((time.perf_counter() - start) / 200 * 1e3)
    out["physics_ms_per_step"] = round(statistics.median(times), 3)
    env.close()
    return out


def throughput(bench: DatagenBench, workers: int, multisample: int = DEFAULT_MULTISAMPLE) -> dict[str, Any]:
    runs = []
    for _ in range(bench.repeats):
        with tempfile.TemporaryDirectory() as tmp:
            args = datagen.Args(
                out=pathlib.Path(tmp) / "d",
                tasks=bench.tasks,
                successes=bench.successes,
                failures=bench.failures,
                resolution=bench.resolution,
                multisample=multisample,
                workers=workers,
                progress=False,
            )
            runs.append(datagen.main(args))
    return {
        "workers": workers,
        "multisample": multisample,
        "episodes": runs[0]["written"],
        "frames": runs[0]["frames"],
        "wall_s": statistics.median(r["wall_s"] for r in runs),
        "episodes_per_min": statistics.median(r["episodes_per_min"] for r in runs),
        "frames_per_s": statistics.median(r["frames_per_s"] for r in runs),
    }


def project_mw50(bench: DatagenBench, frames_per_s: float, workers: int) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as tmp:
        args = datagen.Args(
            out=pathlib.Path(tmp) / "d",
            tasks="mw50",
            successes=1,
            failures=1,
            resolution=bench.resolution,
            workers=workers,
            progress=False,
        )
        summary = datagen.main(args)
        from vlc_trainer.data import Dataset

        data = Dataset(args.out)
        frames = {p: [r.n_frames for r in data if r.policy == p] for p in ("expert", "noisy-0.7")}
    mean = {p: float(np.mean(v)) for p, v in frames.items()}
    total = 50 * (40 * mean["expert"] + 32 * mean["noisy-0.7"])
    return {
        "sample_episodes": summary["written"],
        "sample_frames_per_s": summary["frames_per_s"],
        "mean_frames_expert": round(mean["expert"], 1),
        "mean_frames_noisy": round(mean["noisy-0.7"], 1),
        "noisy_success_rate": round(summary["policies"]["noisy-0.7"]["successes"] / 50, 2),
        "expert_success_rate": round(summary["policies"]["expert"]["successes"] / 50, 2),
        "recipe_frames": int(total),
        "projected_minutes": round(total / frames_per_s / 60, 1),
    }


def run(bench: DatagenBench) -> dict[str, Any]:
    results: dict[str, Any] = {"costs": frame_and_step_costs(bench.repeats)}
    results["throughput"] = [throughput(bench, w) for w in bench.workers]
    best = max(results["throughput"], key=lambda r: r["workers"])
    base = min(results["throughput"], key=lambda r: r["workers"])
    results["speedup"] = round(best["frames_per_s"] / base["frames_per_s"], 2)
    if bench.msaa_off:
        results["throughput_msaa_off"] = off = throughput(bench, best["workers"], multisample=0)
        results["msaa_off_speedup"] = round(off["frames_per_s"] / best["frames_per_s"], 2)
    if bench.project:
        results["mw50_projection"] = project_mw50(bench, best["frames_per_s"], best["workers"])
    _print(bench, results)
    write_json(bench.json_out, results)
    return results


def _print(bench: DatagenBench, r: dict[str, Any]) -> None:
    print("\n## frame and step costs (median ms)")
    for key, value in r["costs"].items():
        print(f"- {key}: {value}")
    print(f"\n## vlc-datagen throughput ({bench.tasks}; {bench.successes}+{bench.failures} per task; "
          f"{bench.resolution} px; median of {bench.repeats})")  # fmt: skip
    print("| workers | episodes | frames | wall s | episodes/min | frames/s |")
    print("|---|---|---|---|---|---|")
    for t in r["throughput"]:
        print(
            f"| {t['workers']} | {t['episodes']} | {t['frames']} | {t['wall_s']} | {t['episodes_per_min']} | {t['frames_per_s']} |"
        )
    print(f"\nspeed-up of {max(bench.workers)} workers over {min(bench.workers)}: {r['speedup']}x")
    if "throughput_msaa_off" in r:
        off = r["throughput_msaa_off"]
        print(f"multisampling off (--multisample 0), {off['workers']} workers: {off['frames_per_s']} frames/s, "
              f"{r['msaa_off_speedup']}x the default 4 samples")  # fmt: skip
    if "mw50_projection" in r:
        p = r["mw50_projection"]
        print("\n## MW50 recipe (40 expert + 32 noisy per task), projected")
        for key, value in p.items():
            print(f"- {key}: {value}")
