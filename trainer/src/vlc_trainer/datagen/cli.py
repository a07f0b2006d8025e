"""vlc-datagen: Meta-World videos for reward training, labelled by their real outcome.

Per task: `--successes` expert episodes, `--failures` noisy-expert episodes (random action
with probability `--noise-prob`) and `--stopped` expert episodes cut before success, each
from its own reproducible scene (or sharing scenes with `--scenes`). Every episode is
labelled by the env's success flag: a noisy episode that succeeds is kept as a success of
`noisy-0.7`. Rerunning with the same settings skips finished episodes; the same `--seed`
gives the same episodes.

    vlc-datagen --tasks reach-v3,drawer-open-v3 --successes 2 --failures 2 --out data/demo
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
import dataclasses
import multiprocessing
import os
import pathlib
import sys
import time
from typing import TYPE_CHECKING, Any

import tqdm

import vlc_trainer
from vlc_client.render_spec import DEFAULT_MULTISAMPLE, DEFAULT_SIZE, RenderSpec
from vlc_client.tasks import resolve_tasks
from vlc_trainer import entrypoint
from vlc_trainer.data import DatasetWriter
from vlc_trainer.datagen.policies import KINDS, PolicySpec

if TYPE_CHECKING:
    from vlc_trainer.datagen.worker import Job, JobResult

# The workers (the simulator and renderer) load in plan() and main(), after the arguments are
# parsed: --help and a bad argument answer in well under a second.


@dataclasses.dataclass(frozen=True)
class Args:
    out: pathlib.Path
    """Dataset directory (created; an existing dataset made with the same settings is resumed)."""
    tasks: str = "mw50"
    """Task set (mw50, mw40, mw10) or a comma-separated list of v3 task names."""
    successes: int = 40
    """Expert episodes per task (the paper's MW50 has 40; the expert succeeds in about 98%)."""
    failures: int = 32
    """Noisy-expert episodes per task (the paper's MW50 has about 32 failures per task)."""
    stopped: int = 0
    """Expert episodes per task cut at 50-90% of the way to success (expert-like failures)."""
    noise_prob: float = 0.7
    """Probability that a noisy episode's action is replaced by a uniform random one."""
    max_steps: int = 200
    """Episode cap in env steps (the official failure videos are 200 steps)."""
    stop_on_success: bool = True
    """End an episode at its first successful step."""
    frame_stride: int = 2
    """Render every k-th step (and the last), but never fewer than 24 frames when possible."""
    camera: str = "corner"
    """Camera: corner, corner2, corner3, corner4, topview, behindGripper, gripperPOV."""
    resolution: int = DEFAULT_SIZE
    """Square frame size in pixels (16-1024)."""
    shadows: bool = False
    """Render shadows (about 5x slower on the CPU)."""
    multisample: int = DEFAULT_MULTISAMPLE
    """MSAA samples per pixel (0, 2, 4, 8, 16). 4 is what the shipped critics were trained on; 0 renders about 2x faster, for a critic trained on such data."""
    scenes: int = 0
    """0: a scene of its own for every episode. S > 0: episode i of every policy uses scene i mod S, so successes and failures share initial states (the evaluation protocol)."""
    seed: int = 0
    """Seed of the scenes and the action noise; a different seed gives unseen scenes."""
    workers: int = 0
    """Worker processes (spawned); 0 = one per CPU core, 1 = in this process."""
    progress: bool = True
    """Show a progress bar."""
    lerobot_out: pathlib.Path | None = None
    """Also write the finished dataset here as a LeRobot dataset (format v3.0: parquet + one AV1 mp4; a new directory)."""
    lerobot_crf: int = 30
    """The LeRobot video's AV1 quality (LeRobot's default 30; lower is closer to the renders and larger)."""

    def __post_init__(self) -> None:
        if self.lerobot_out is not None and self.lerobot_out.exists():
            raise ValueError(f"--lerobot-out {self.lerobot_out} exists: the export writes a new directory")
        if not 0 <= self.lerobot_crf <= 63:
            raise ValueError(f"--lerobot-crf must be in 0-63, got {self.lerobot_crf}")
        for name in ("successes", "failures", "stopped", "scenes", "workers"):
            if getattr(self, name) < 0:
                raise ValueError(f"--{name} must be >= 0, got {getattr(self, name)}")
        if not 1 <= self.max_steps <= 500:
            raise ValueError(f"--max-steps must be in 1-500 (Meta-World's limit), got {self.max_steps}")
        if self.frame_stride < 1:
            raise ValueError(f"--frame-stride must be >= 1, got {self.frame_stride}")
        _ = self.render_spec  # validates camera, resolution and multisampling
        PolicySpec("noisy", self.noise_prob)
        resolve_tasks(self.tasks)

    @property
    def render_spec(self) -> RenderSpec:
        return RenderSpec(
            self.camera, self.resolution, self.resolution, shadows=self.shadows, multisample=self.multisample
        )

    def policies(self) -> list[tuple[PolicySpec, int]]:
        return [
            (PolicySpec("expert"), self.successes),
            (PolicySpec("noisy", self.noise_prob), self.failures),
            (PolicySpec("expert-stopped"), self.stopped),
        ]

    def dataset_info(self) -> dict[str, Any]:
        """What defines the data: a resumed run must agree on all of it."""
        from importlib.metadata import version

        return {
            "created_by": f"vlc-datagen {vlc_trainer.__version__}",
            "render": self.render_spec.to_dict(),
            "frame_stride": self.frame_stride,
            "max_steps": self.max_steps,
            "stop_on_success": self.stop_on_success,
            "seed": self.seed,
            "scenes": self.scenes,
            "metaworld": version("metaworld"),
            "mujoco": version("mujoco"),
        }


def plan(args: Args) -> list[Job]:
    """Every episode of the run, sorted by task and scene so workers reuse their envs."""
    from vlc_client.sim.env import Scene
    from vlc_trainer.datagen import worker
    from vlc_trainer.datagen.worker import Job

    jobs = []
    for task in resolve_tasks(args.tasks):
        for policy, count in args.policies():
            kind = KINDS.index(policy.kind)
            for i in range(count):
                number = i % args.scenes if args.scenes else i * len(KINDS) + kind
                seed = worker.episode_seed(args.seed, task, policy.name, i)
                jobs.append(Job(task, policy, i, Scene.numbered(task, args.seed, number), seed))
    # The order a Dataset reads its records in (data.dataset.generation_order).
    return sorted(jobs, key=lambda j: (j.task, j.scene.mt1_seed, j.scene.index, j.episode_id))


def main(args: Args) -> dict[str, Any]:
    """Generate (or finish) the dataset; returns the run's summary, also printed."""
    from vlc_trainer.datagen import worker
    from vlc_trainer.datagen.worker import Settings

    writer = DatasetWriter(args.out, args.dataset_info())
    jobs = plan(args)
    todo = [job for job in jobs if not writer.finished(job.episode_id)]
    settings = Settings(args.out, args.render_spec, args.frame_stride, args.max_steps, args.stop_on_success)
    workers = min(args.workers or os.cpu_count() or 1, max(1, len(todo)))

    results: list[JobResult] = []
    outcomes: collections.Counter[str] = collections.Counter()
    bar = tqdm.tqdm(total=len(todo), unit="ep", desc="vlc-datagen", disable=not args.progress, file=sys.stderr)
    start = time.perf_counter()

    def finish(result: JobResult) -> None:
        writer.append(result.record)
        results.append(result)
        outcomes["success" if result.record.success else "failure"] += 1
        bar.update()
        bar.set_postfix(outcomes)

    try:
        if workers == 1:
            try:
                for job in todo:
                    finish(worker.run_job(job, settings))
            finally:
                worker.close()
        else:
            # spawn, not fork: forked MuJoCo/EGL (and Zenoh) state hangs or breaks.
            context = multiprocessing.get_context("spawn")
            with cf.ProcessPoolExecutor(workers, mp_context=context) as pool:
                futures = {pool.submit(worker.run_job, job, settings): job for job in todo}
                try:
                    for future in cf.as_completed(futures):
                        try:
                            finish(future.result())
                        except Exception as err:
                            raise RuntimeError(f"episode {futures[future].episode_id} failed: {err}") from err
                except BaseException:
                    pool.shutdown(cancel_futures=True)
                    raise
    finally:
        bar.close()

    wall = time.perf_counter() - start
    summary = _summarize(args, jobs, todo, results, writer, wall, workers)
    _print_summary(summary)
    if args.lerobot_out is not None:
        from vlc_trainer.data import Dataset
        from vlc_trainer.lerobot.export import export

        summary["lerobot"] = export(Dataset(args.out), args.lerobot_out, crf=args.lerobot_crf, progress=args.progress)
        print(f"  as a LeRobot dataset: {summary['lerobot']['out']} ({summary['lerobot']['frames']} frames at "
              f"{summary['lerobot']['fps']:g} fps, video {summary['lerobot']['video_bytes']} bytes)")  # fmt: skip
    return summary


def _summarize(args, jobs, todo, results, writer, wall, workers) -> dict[str, Any]:
    per_policy: dict[str, dict[str, int]] = {}
    for record in writer.records.values():
        counts = per_policy.setdefault(record.policy, {"episodes": 0, "successes": 0})
        counts["episodes"] += 1
        counts["successes"] += int(record.success)
    frames = sum(r.record.n_frames for r in results)
    return {
        "out": str(args.out),
        "planned": len(jobs),
        "written": len(results),
        "skipped": len(jobs) - len(todo),
        "workers": workers,
        "wall_s": round(wall, 2),
        "episodes_per_min": round(60 * len(results) / wall, 1) if results and wall > 0 else None,
        "frames": frames,
        "frames_per_s": round(frames / wall, 1) if results and wall > 0 else None,
        "render_s": round(sum(r.render_s for r in results), 2),
        "physics_s": round(sum(r.physics_s for r in results), 2),
        "policies": per_policy,
    }


def _print_summary(s: dict[str, Any]) -> None:
    print(f"wrote {s['written']} episodes ({s['skipped']} already there) to {s['out']}")
    if s["written"]:
        print(
            f"  {s['wall_s']} s with {s['workers']} worker(s): {s['episodes_per_min']} episodes/min, "
            f"{s['frames_per_s']} frames/s (render {s['render_s']} s, physics {s['physics_s']} s, summed over workers)"
        )
    for policy, c in s["policies"].items():
        rate = 100 * c["successes"] / c["episodes"] if c["episodes"] else 0
        print(f"  {policy:15s} {c['episodes']:5d} episodes, {c['successes']:5d} succeeded ({rate:.0f}%)")


def cli() -> None:
    entrypoint.run(
        "vlc-datagen", Args, main, __doc__, expected=(*entrypoint.EXPECTED, RuntimeError),
        interrupted="interrupted; finished episodes are kept, rerun to resume",
    )  # fmt: skip


if __name__ == "__main__":
    cli()
