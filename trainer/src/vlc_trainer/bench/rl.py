"""`vlc-bench rl`: does the critic's reward help SAC? VLC + sparse vs sparse only vs dense.

The paper's Table 1 protocol scaled down to this machine: a few easy Meta-World tasks,
several seeds, a fixed budget of environment steps (the paper trains for millions), the
success rate of the deterministic policy over fixed evaluation scenes every --eval-every
steps. Each run is a real `vlc-actor` process; VLC runs share one real `vlc-server`
(the given checkpoint). Long: hours here, never in CI.

Writes OUT/results.json, OUT/curves.png (mean success rate over seeds vs env steps, one panel
per task) and prints a markdown table (final and best success rate, mean over seeds).
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import shutil
import statistics
import subprocess
import sys
import time
from typing import Any, Literal

from vlc_client.bus import free_loopback_endpoint
from vlc_client.signals import stop_processes
from vlc_client.sim.tasks import caption_of
from vlc_service import checkpoint


@dataclasses.dataclass(frozen=True)
class RLBench:
    """Success-rate curves of SAC with VLC + sparse, sparse only and dense rewards."""

    tasks: tuple[str, ...] = ("reach-v3", "button-press-topdown-v3")
    """Meta-World tasks (easy ones: a CPU budget)."""
    rewards: tuple[Literal["vlc", "sparse", "dense"], ...] = ("vlc", "sparse", "dense")
    """Reward modes of vlc-actor."""
    seeds: int = 3
    """Seeds per task and reward."""
    steps: int = 20_000
    """Environment steps per run."""
    episode_steps: int = 200
    """Episode length."""
    learning_starts: int = 2000
    """Random steps before SAC's first update."""
    eval_every: int = 2000
    """Evaluate every this many steps."""
    eval_episodes: int = 10
    """Evaluation episodes (fixed scenes)."""
    parallel: int = 2
    """Runs at a time (one per core)."""
    pipeline: int = 4
    """--pipeline of the VLC runs."""
    checkpoint: pathlib.Path = checkpoint.default_checkpoint()
    """The critic (default: the shipped models/vlc-mw50)."""
    out: pathlib.Path = pathlib.Path("runs/bench-rl")
    """Where runs, results.json and curves.png go."""
    report_only: bool = False
    """Run nothing: rebuild results.json, curves.png and the table from the runs already in --out."""
    resume: bool = True
    """Keep the runs in --out that reached --steps and run only the others (unfinished ones start over)."""

    def __post_init__(self) -> None:
        for task in self.tasks:
            caption_of(task)  # an unknown task: ValueError naming close matches
        if not self.tasks or not self.rewards:
            raise ValueError("--tasks and --rewards need at least one name each")
        if (
            min(self.seeds, self.steps, self.episode_steps, self.parallel, self.eval_episodes) < 1
            or self.eval_every < 0
        ):
            raise ValueError(
                "--seeds, --steps, --episode-steps, --parallel, --eval-episodes must be >= 1, --eval-every >= 0"
            )


def actor_command(bench: RLBench, task: str, reward: str, seed: int, endpoint: str) -> list[str]:
    argv = [sys.executable, "-m", "vlc_client.actor.cli", "--task", task, "--reward", reward, "--seed", str(seed),
            "--total-steps", str(bench.steps), "--learning-starts", str(bench.learning_starts),
            "--max-episode-steps", str(bench.episode_steps), "--eval-every", str(bench.eval_every),
            "--eval-episodes", str(bench.eval_episodes), "--out", str(bench.out / f"{task}-{reward}-{seed}"),
            "--threads", "1"]  # fmt: skip
    if reward == "vlc":
        argv += ["--connect", endpoint, "--namespace", "bench-rl", "--pipeline", str(bench.pipeline)]
    return argv


def finished(bench: RLBench, task: str, reward: str, seed: int) -> bool:
    curve = curves(bench.out / f"{task}-{reward}-{seed}")
    return bool(curve) and curve[-1][0] == bench.steps


def curves(run_dir: pathlib.Path) -> list[tuple[int, float]]:
    path = run_dir / "metrics.jsonl"
    lines = [json.loads(x) for x in path.read_text().splitlines()] if path.exists() else []
    return [(x["step"], x["eval_success_rate"]) for x in lines if "eval_success_rate" in x]


def run(bench: RLBench) -> dict[str, Any]:
    bench.out.mkdir(parents=True, exist_ok=True)
    if bench.report_only:
        return report(bench, failed=[], wall_s=None)
    jobs = [(t, r, s) for s in range(bench.seeds) for t in bench.tasks for r in bench.rewards]
    if bench.resume:
        done = [j for j in jobs if finished(bench, *j)]
        if done:
            print(f"  kept {len(done)} finished run(s) in {bench.out}", flush=True)
        jobs = [j for j in jobs if j not in done]
    for job in jobs:  # a run that did not finish starts over: its metrics file is appended to
        shutil.rmtree(bench.out / f"{job[0]}-{job[1]}-{job[2]}", ignore_errors=True)
    endpoint = free_loopback_endpoint()
    server = None
    if any(r == "vlc" for _, r, _ in jobs):
        server = subprocess.Popen(
            [sys.executable, "-m", "vlc_service.server.cli", "--checkpoint", str(bench.checkpoint),
             "--listen", endpoint, "--namespace", "bench-rl", "--threads", "1", "--no-follow-models",
             "--log-level", "warning"], stdout=subprocess.DEVNULL,
        )  # fmt: skip
    running: list[tuple[tuple[str, str, int], subprocess.Popen, Any]] = []
    failed = []
    started = time.monotonic()
    try:
        while jobs or running:
            while jobs and len(running) < bench.parallel:
                job = jobs.pop(0)
                log = (bench.out / f"{job[0]}-{job[1]}-{job[2]}.log").open("w")
                argv = actor_command(bench, *job, endpoint)
                env = {**os.environ, "PYTHONUNBUFFERED": "1"}
                running.append((job, subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=env), log))
                print(f"  started {job[0]} / {job[1]} / seed {job[2]}", flush=True)
            time.sleep(1)
            for entry in list(running):
                job, process, log = entry
                if process.poll() is not None:
                    running.remove(entry)
                    log.close()
                    if process.returncode != 0:
                        failed.append(job)
                    print(f"  done {job[0]} / {job[1]} / seed {job[2]}: exit {process.returncode} "
                          f"({time.monotonic() - started:.0f} s)", flush=True)  # fmt: skip
    finally:
        stop_processes(process for _, process, _ in running)  # the actors save their policies
        for job, _, log in running:
            log.close()
            print(f"  stopped {job[0]} / {job[1]} / seed {job[2]} (unfinished: it starts over next time)", flush=True)
        if server is not None:
            stop_processes([server])
    return report(bench, failed, round(time.monotonic() - started))


def report(bench: RLBench, failed: list, wall_s: int | None) -> dict[str, Any]:
    """results.json, curves.png and the table from the runs' metrics; unfinished runs are listed apart."""
    results: dict[str, Any] = {"config": json.loads(json.dumps(dataclasses.asdict(bench), default=str)), "runs": {}}
    unfinished = []
    for t in bench.tasks:
        for r in bench.rewards:
            runs = []
            for s in range(bench.seeds):
                curve = curves(bench.out / f"{t}-{r}-{s}")
                if curve and curve[-1][0] == bench.steps:
                    runs.append(curve)
                elif curve:
                    unfinished.append({"run": f"{t}/{r}/{s}", "curve": curve})
            results["runs"][f"{t}/{r}"] = runs
    results["unfinished"] = unfinished
    results["failed"] = [list(j) for j in failed]
    results["wall_s"] = wall_s
    (bench.out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    plot(bench, results)
    print_table(bench, results)
    return results


def mean_curve(runs: list[list[tuple[int, float]]]) -> list[tuple[int, float]]:
    steps = sorted({s for run in runs for s, _ in run})
    out = []
    for step in steps:
        values = [rate for run in runs for s, rate in run if s == step]
        out.append((step, statistics.mean(values)))
    return out


def plot(bench: RLBench, results: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(bench.tasks), figsize=(5 * len(bench.tasks), 3.6), squeeze=False)
    for ax, task in zip(axes[0], bench.tasks, strict=True):
        for reward in bench.rewards:
            runs = results["runs"][f"{task}/{reward}"]
            curve = mean_curve(runs)
            if curve:
                label = f"{reward} ({len(runs)} seed{'s' if len(runs) != 1 else ''})"
                ax.plot([s for s, _ in curve], [100 * v for _, v in curve], marker="o", label=label)
        ax.set_title(task)
        ax.set_xlabel("environment steps")
        ax.set_ylabel("success rate, % (mean over finished seeds)")
        ax.set_ylim(-5, 105)
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(bench.out / "curves.png", dpi=110)
    plt.close(fig)


def print_table(bench: RLBench, results: dict[str, Any]) -> None:
    print(f"\n## SAC success rate after {bench.steps} env steps (mean over finished seeds, {bench.eval_episodes} "
          f"eval episodes each; final / best [seeds])")  # fmt: skip
    print("| task | " + " | ".join(bench.rewards) + " |")
    print("|---|" + "---|" * len(bench.rewards))
    for task in bench.tasks:
        cells = []
        for reward in bench.rewards:
            runs = [run for run in results["runs"][f"{task}/{reward}"] if run]
            if not runs:
                cells.append("n/a")
                continue
            final = statistics.mean(run[-1][1] for run in runs)
            best = statistics.mean(max(rate for _, rate in run) for run in runs)
            cells.append(f"{final:.0%} / {best:.0%} [{len(runs)}]")
        print(f"| {task} | " + " | ".join(cells) + " |")
    unfinished = ", ".join(f"{u['run']} (to step {u['curve'][-1][0]})" for u in results["unfinished"]) or "none"
    print(f"curves: {bench.out / 'curves.png'}; wall {results['wall_s']} s; failed runs: {results['failed'] or 'none'}; "
          f"unfinished (left out): {unfinished}")  # fmt: skip
