"""`vlc-bench rl`: does the critic's reward help SAC? VLC + sparse vs sparse only vs dense.

The paper's Table 1 protocol scaled down to this machine: a few easy Meta-World tasks,
several seeds, a fixed budget of environment steps (the paper trains for millions), the
success rate of the deterministic policy over fixed evaluation scenes every --eval-every
steps. Each run is a real `vlc-actor` process; VLC runs share one real `vlc-server`
(the given checkpoint). Long: hours here, never in CI.

Tasks named in --held-out-tasks are rewarded by --held-out-checkpoint instead (a second server),
a critic that never saw them: the paper's Table 2 setting (VLC-MW40 on MW10).

Writes OUT/results.json, OUT/curves.png (mean success rate over seeds vs env steps, one panel
per task, the band spanning the seeds) and prints a markdown table: per task and reward the
final success rate (mean over seeds, 95% t-interval), the best, the steps the mean curve needs
to reach sparse's final success, and the critic's offline reward alignment on that task (from
the eval JSONs beside its checkpoint). --summary-out writes that table as JSON. Stopped (SIGTERM,
Ctrl-C), it stops its actors (they save their policies) and servers, and still reports the
runs that finished; --resume then goes on with the stopped runs from their last checkpoint
(vlc-actor writes one every --checkpoint-every steps), so no session's work is lost.
"""

from __future__ import annotations

import json
import os
import pathlib
import shutil
import statistics
import subprocess
import sys
import time
from typing import Any

from vlc_client.bus import free_loopback_endpoint
from vlc_client.entrypoint import flags_of
from vlc_client.server_process import start_server, wait_for_server_at
from vlc_client.signals import stop_processes
from vlc_service.server.cli import private_server_flags
from vlc_trainer.bench.options import RLBench, run_name
from vlc_trainer.bench.proc import cpu_seconds
from vlc_trainer.bench.results import config_json, write_json
from vlc_trainer.bench.rl_loop import namespace_of, print_round_table, round_summary, start_loop


def actor_command(bench: RLBench, task: str, reward: str, seed: int, endpoint: str, resume: bool = False) -> list[str]:
    """vlc-actor's command line, built from its own options (flags for the fields not at their
    defaults, so its defaults stay its own); a vlc-loop run is a VLC run against its loop's server.
    `resume`: the run goes on from the checkpoint in its directory."""
    from vlc_client.actor.options import Args as ActorArgs
    from vlc_client.bus import BusConfig

    vlc = reward in ("vlc", "vlc-loop")
    critic = {"bus": BusConfig(connect=(endpoint,)), "pipeline": bench.pipeline, "w_vlc": bench.w_vlc,
              "namespace": namespace_of(task, seed) if reward == "vlc-loop" else bench.critic_of(task)[1],
              "camera_thread": bench.camera_thread, "vlc_after_success": bench.vlc_after_success}  # fmt: skip
    actor = ActorArgs(task=task, reward="vlc" if vlc else reward, seed=seed, total_steps=bench.steps,
                      learning_starts=bench.learning_starts, max_episode_steps=bench.episode_steps,
                      eval_every=bench.eval_every, eval_episodes=bench.eval_episodes,
                      out=bench.run_dir(task, reward, seed), threads=1, device=bench.device, sac=bench.sac,
                      resume=resume, **(critic if vlc else {}))  # fmt: skip
    return [sys.executable, "-m", "vlc_client.actor.cli", *flags_of(actor)]


def finished(bench: RLBench, task: str, reward: str, seed: int) -> bool:
    return complete(bench, run_curve(bench, task, reward, seed)[0])


def resumable(bench: RLBench, task: str, reward: str, seed: int) -> bool:
    """A stopped run its actor can go on with: a vlc-actor checkpoint in its directory (a
    vlc-loop run's loop is not checkpointed: it starts over)."""
    from vlc_client.actor.checkpoint import FILE

    return reward != "vlc-loop" and (bench.run_dir(task, reward, seed) / FILE).exists()


def complete(bench: RLBench, curve: list[tuple[int, float]]) -> bool:
    return bool(curve) and curve[-1][0] == bench.steps


def run_curve(bench: RLBench, task: str, reward: str, seed: int) -> tuple[list[tuple[int, float]], bool]:
    """The run's curve from --out, or from --record when --out lacks the finished run; and
    whether it came from --record."""
    curve = curves(bench.run_dir(task, reward, seed))
    recorded = bench.recorded_dir(task, reward, seed)
    if recorded is not None and not complete(bench, curve) and (kept := curves(recorded)):
        return kept, True
    return curve, False


RECORDED_RUN_FILES = ("metrics.jsonl", "policy.json")  # the curve; the settings, summary and profile


def record_run(bench: RLBench, task: str, reward: str, seed: int) -> None:
    """--record: copy a finished run's curve and settings beside the others (atomically: a
    reader sees the old copy or the new, never half)."""
    from vlc_client.atomic_files import write_bytes

    target = bench.recorded_dir(task, reward, seed)
    if target is None:
        return
    source = bench.run_dir(task, reward, seed)
    target.mkdir(parents=True, exist_ok=True)
    for name in RECORDED_RUN_FILES:
        if (source / name).is_file():
            write_bytes(target / name, (source / name).read_bytes())


def curves(run_dir: pathlib.Path) -> list[tuple[int, float]]:
    path = run_dir / "metrics.jsonl"
    lines = [json.loads(x) for x in path.read_text().splitlines()] if path.exists() else []
    return [(x["step"], x["eval_success_rate"]) for x in lines if "eval_success_rate" in x]


def start_servers(bench: RLBench, jobs: list[tuple[str, str, int]]) -> tuple[list[subprocess.Popen], dict[str, str]]:
    """One vlc-server per critic the VLC jobs need, each on its own loopback endpoint (the
    endpoints by namespace), every one up before an actor is started to wait for it."""
    critics = sorted({bench.critic_of(t) for t, r, _ in jobs if r == "vlc"})  # vlc-loop runs start their own
    endpoints = {namespace: free_loopback_endpoint() for _, namespace in critics}
    servers: list[subprocess.Popen] = []
    try:
        for path, namespace in critics:
            servers.append(start_server(
                private_server_flags(path, endpoints[namespace], namespace, threads=1, device=bench.device),
                stdout=subprocess.DEVNULL,
            ))  # fmt: skip
        for server, (_, namespace) in zip(servers, critics, strict=True):
            wait_for_server_at(endpoints[namespace], namespace, server, timeout=300)
    except BaseException:  # one did not come up, or a stop came meanwhile: none is left behind
        stop_processes(servers)
        raise
    return servers, endpoints


def run(bench: RLBench) -> dict[str, Any]:
    optimum_figures(bench)  # a bad --optimum fails now, not after the runs
    bench.out.mkdir(parents=True, exist_ok=True)
    if bench.report_only:
        return report(bench, failed=[], wall_s=None, recorded=recorded_results(bench.out / "results.json"))
    jobs = [(t, r, s) for s in bench.seed_range for t in bench.tasks for r in bench.rewards]
    if bench.resume:
        done = [j for j in jobs if finished(bench, *j)]
        if done:
            print(f"  kept {len(done)} finished run(s) in {bench.out}", flush=True)
        jobs = [j for j in jobs if j not in done]
    going_on = {j for j in jobs if bench.resume and resumable(bench, *j)}
    if going_on:
        print(f"  going on with {len(going_on)} stopped run(s) from their checkpoints", flush=True)
    for job in jobs:  # any other run that did not finish starts over
        if job not in going_on:
            shutil.rmtree(bench.run_dir(*job), ignore_errors=True)
    servers: list[subprocess.Popen] = []
    running: list[tuple[tuple[str, str, int], subprocess.Popen, Any]] = []
    loops: dict[tuple[str, str, int], list[subprocess.Popen]] = {}  # a vlc-loop run's server and trainer
    loop_cpu_s: dict[str, list] = {}
    failed = []
    started = time.monotonic()
    interrupted = False
    try:
        servers, endpoints = start_servers(bench, jobs)  # a stop meanwhile is reported like one later
        while jobs or running:
            while jobs and len(running) < bench.parallel:
                job = jobs.pop(0)
                log = (bench.out / f"{run_name(*job)}.log").open("a" if job in going_on else "w")
                endpoint = endpoints.get(bench.critic_of(job[0])[1], "")
                if job[1] == "vlc-loop":
                    loop_log = (bench.out / f"{run_name(*job)}.loop.log").open("w")
                    endpoint, loops[job] = start_loop(bench, job[0], job[2], loop_log)
                argv = actor_command(bench, *job, endpoint, resume=job in going_on)
                env = {**os.environ, "PYTHONUNBUFFERED": "1"}
                running.append((job, subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=env), log))
                print(f"  started {job[0]} / {job[1]} / seed {job[2]}", flush=True)
            time.sleep(1)
            for entry in list(running):
                job, process, log = entry
                if process.poll() is not None:
                    running.remove(entry)
                    log.close()
                    if job in loops:  # its critic's work, then its server and trainer stop
                        loop_cpu_s["/".join(map(str, job))] = [cpu_seconds(p.pid) for p in loops[job]]
                        stop_processes(loops.pop(job))
                    if process.returncode != 0:
                        failed.append(job)
                    elif finished(bench, *job):
                        record_run(bench, *job)
                    print(f"  done {job[0]} / {job[1]} / seed {job[2]}: exit {process.returncode} "
                          f"({time.monotonic() - started:.0f} s)", flush=True)  # fmt: skip
    except KeyboardInterrupt:  # SIGTERM or Ctrl-C: stop everything, then still report what finished
        interrupted = True
    finally:
        stop_processes(process for _, process, _ in running)  # the actors save their policies
        for job, _, log in running:
            log.close()
            then = "goes on from its last checkpoint" if resumable(bench, *job) else "starts over"
            print(f"  stopped {job[0]} / {job[1]} / seed {job[2]} (unfinished: with --resume it {then})", flush=True)
        servers_cpu_s = [cpu_seconds(server.pid) for server in servers]  # before they stop: their work for the runs
        stop_processes([*servers, *(p for procs in loops.values() for p in procs)])
    results = report(bench, failed, round(time.monotonic() - started), servers_cpu_s)
    results["loops_cpu_s"] = loop_cpu_s  # per vlc-loop run: [its server's, its vlc-loop's] CPU seconds
    write_json(bench.out / "results.json", results)
    if interrupted:
        raise KeyboardInterrupt  # the CLI's exit status 130 says the bench was stopped
    return results


# What only the runs themselves can record (the settings they ran with, what their processes cost,
# how they ended): a report from their metrics alone (--report-only) keeps these as recorded.
RECORDED_FIELDS = ("config", "servers_cpu_s", "loops_cpu_s", "wall_s", "failed")


def recorded_results(path: pathlib.Path) -> dict[str, Any]:
    """The fields of an earlier results.json that its runs recorded ({} when there is none)."""
    try:
        results = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return {}
    return {k: results[k] for k in RECORDED_FIELDS if k in results}


def report(
    bench: RLBench,
    failed: list,
    wall_s: int | None,
    servers_cpu_s: list | None = None,
    recorded: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """results.json, curves.png and the table from the runs' metrics; unfinished runs are listed apart.
    `recorded`: the fields an earlier results.json recorded, kept instead of this call's."""
    results: dict[str, Any] = {"config": config_json(bench), "runs": {}, "servers_cpu_s": servers_cpu_s or []}
    unfinished = []
    for t in bench.tasks:
        for r in bench.rewards:
            runs = []
            for s in bench.seed_range:
                curve, from_record = run_curve(bench, t, r, s)
                if complete(bench, curve):
                    runs.append(curve)
                    if not from_record:  # --record: also the runs that finished before it was asked for
                        record_run(bench, t, r, s)
                elif curve:
                    unfinished.append({"run": f"{t}/{r}/{s}", "curve": curve})
            results["runs"][f"{t}/{r}"] = runs
    results["unfinished"] = unfinished
    results["profiles"] = profiles(bench)
    results["failed"] = [list(j) for j in failed]
    results["wall_s"] = wall_s
    results["summary"] = summarise(bench, results["runs"])
    results["loop_rounds"] = {f"{t}/vlc-loop/{s}": round_summary(bench.run_dir(t, "vlc-loop", s))
                              for t in bench.tasks for s in bench.seed_range if "vlc-loop" in bench.rewards}  # fmt: skip
    results |= recorded or {}
    write_json(bench.out / "results.json", results)
    write_json(bench.summary_out, results["summary"])
    plot(bench, results)
    print_table(bench, results)
    print_round_table(results["loop_rounds"])
    return results


def profiles(bench: RLBench) -> dict[str, Any]:
    """Each finished run's profile (vlc-actor's policy.json: steps/s, where each step's time went)."""
    out = {}
    recorded = sorted(bench.record.glob("*/policy.json")) if bench.record is not None else []
    for path in [*recorded, *sorted(bench.out.glob("*/policy.json"))]:  # --out's own copy wins
        try:
            profile = json.loads(path.read_text()).get("profile")
        except (OSError, json.JSONDecodeError):
            continue
        if profile:
            out[path.parent.name] = profile
    return out


# Two-sided 95% Student t quantiles by degrees of freedom (seeds - 1); 1.96 beyond the table.
T95 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262, 10: 2.228}


def interval95(values: list[float], bounds: tuple[float, float] = (0.0, 1.0)) -> tuple[float, float]:
    """95% t-interval of the mean over seeds, clipped to `bounds` (a rate's by default); a single seed gives its value."""
    mean = statistics.mean(values)
    if len(values) < 2:
        return mean, mean
    half = T95.get(len(values) - 1, 1.96) * statistics.stdev(values) / len(values) ** 0.5
    return max(bounds[0], mean - half), min(bounds[1], mean + half)


def steps_to_reach(curve: list[tuple[int, float]], level: float) -> int | None:
    """The first evaluation step at which a (mean) curve reaches `level`; None if it never does."""
    return next((step for step, rate in curve if rate >= level), None)


def offline_alignment(path: pathlib.Path, task: str) -> float | None:
    """The critic's reward alignment on `task` from the vlc-eval JSONs beside its checkpoint."""
    for eval_json in sorted(path.glob("eval-*.json")):
        try:
            value = json.loads(eval_json.read_text()).get("per_task", {}).get(task, {}).get("reward_alignment")
        except (OSError, json.JSONDecodeError):
            continue
        if isinstance(value, float) and value == value:  # not NaN
            return round(value, 4)  # 4 places: printing it to 2 must not round twice
    return None


OPTIMUM_FIGURES = ("success_at_optimum", "critic+sparse_success", "sparse_success", "pairs")


def optimum_figures(bench: RLBench) -> dict[str, dict[str, Any]]:
    """Per task, the figures of the --optimum critics in --optimum-from at their largest budget
    (the first critic naming a figure gives it), each with the critic it came from."""
    if not bench.optimum:
        return {}
    critics = json.loads(bench.optimum_from.read_text()).get("critics", {})
    missing = [name for name in bench.optimum if name not in critics]
    if missing:
        raise ValueError(f"--optimum {missing} are not in {bench.optimum_from} (it has {', '.join(critics)})")
    out: dict[str, dict[str, Any]] = {}
    for name in bench.optimum:
        summary = critics[name]
        per_task = summary["by_budget"][str(summary["budget"])]["per_task"]
        for task, figures in per_task.items():
            row = out.setdefault(task, {})
            for key in OPTIMUM_FIGURES:
                if figures.get(key) is not None and key not in row:
                    row[key] = figures[key]
                    row.setdefault("from", {})[key] = f"{name} at {summary['budget']} plans"
    return out


def first_success(curve: list[tuple[int, float]]) -> int | None:
    """The first evaluation step at which a run's policy succeeds at all; None if it never does."""
    return steps_to_reach(curve, 1e-9)


def summarise(bench: RLBench, runs: dict[str, list]) -> dict[str, Any]:
    """Per task and reward: final and best success (mean over seeds, 95% interval), the seeds, the
    steps its mean curve needs to reach sparse's final success and 50%, each seed's first success,
    and the critic's offline alignment (and, with --optimum, what a planner makes of the critic)."""
    summary: dict[str, Any] = {"steps": bench.steps, "eval_episodes": bench.eval_episodes,
                               "sac": "bf16" if bench.sac.bf16 else "float32", "sac_hidden": list(bench.sac.hidden),
                               "vlc_after_success": bench.vlc_after_success, "tasks": {}}  # fmt: skip
    optimum = optimum_figures(bench)
    for task in bench.tasks:
        path, _ = bench.critic_of(task)
        rows: dict[str, Any] = {"critic": path.name, "alignment": offline_alignment(path, task), "rewards": {}}
        if bench.optimum:
            rows["optimum"] = optimum.get(task)
        sparse = [run for run in runs.get(f"{task}/sparse", []) if run]
        sparse_final = statistics.mean(run[-1][1] for run in sparse) if sparse else None
        rows["sparse_final"] = sparse_final
        for reward in bench.rewards:
            finished_runs = [run for run in runs[f"{task}/{reward}"] if run]
            if not finished_runs:
                rows["rewards"][reward] = None
                continue
            finals = [run[-1][1] for run in finished_runs]
            low, high = interval95(finals)
            reach = steps_to_reach(mean_curve(finished_runs), sparse_final) if sparse_final else None
            rows["rewards"][reward] = {
                "final": round(statistics.mean(finals), 3), "final_ci95": [round(low, 3), round(high, 3)],
                "best": round(statistics.mean(max(rate for _, rate in run) for run in finished_runs), 3),
                "seeds": len(finished_runs), "steps_to_sparse_final": reach,
                "steps_to_half": steps_to_reach(mean_curve(finished_runs), 0.5),
                "steps_to_half_seeds": [steps_to_reach(run, 0.5) for run in finished_runs],
                "first_success_steps": [first_success(run) for run in finished_runs],
            }  # fmt: skip
        if rows["rewards"].get("vlc") and rows["rewards"].get("sparse"):
            rows["targets"] = targets(rows["rewards"]["vlc"], rows["rewards"]["sparse"])
        summary["tasks"][task] = rows
    return summary


def targets(vlc: dict[str, Any], sparse: dict[str, Any]) -> dict[str, Any]:
    """Issue 43's two targets on one task: VLC + sparse's final interval wholly above sparse's,
    and how many times fewer steps its mean curve needs to reach sparse's final (None when
    either never reaches it, or sparse's final is 0: there is nothing to reach sooner). Intervals
    need two seeds an arm: with one, "above" is None."""
    reach_vlc, reach_sparse = vlc["steps_to_sparse_final"], sparse["steps_to_sparse_final"]
    speedup = round(reach_sparse / reach_vlc, 2) if reach_vlc and reach_sparse else None
    above = vlc["final_ci95"][0] > sparse["final_ci95"][1] if min(vlc["seeds"], sparse["seeds"]) > 1 else None
    return {"vlc_above_sparse": above, "speedup_to_sparse_final": speedup}


def mean_curve(runs: list[list[tuple[int, float]]]) -> list[tuple[int, float]]:
    """The mean over runs at each evaluation step any of them reached."""
    steps = sorted({s for run in runs for s, _ in run})
    return [(step, statistics.mean(rate for run in runs for s, rate in run if s == step)) for step in steps]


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
                steps = [s for s, _ in curve]
                label = f"{reward} ({len(runs)} seed{'s' if len(runs) != 1 else ''})"
                (line,) = ax.plot(steps, [100 * v for _, v in curve], marker="o", label=label)
                if len(runs) > 1:  # the band spans the seeds
                    lows = [100 * min(r for run in runs for s, r in run if s == step) for step in steps]
                    highs = [100 * max(r for run in runs for s, r in run if s == step) for step in steps]
                    ax.fill_between(steps, lows, highs, color=line.get_color(), alpha=0.15)
        held_out = " (critic never saw it)" if task in bench.held_out_tasks else ""
        ax.set_title(task + held_out)
        ax.set_xlabel("environment steps")
        ax.set_ylabel("success rate, % (mean over finished seeds)")
        ax.set_ylim(-5, 105)
        ax.grid(alpha=0.3)
        if ax.lines:  # no finished run yet: an empty panel, no legend
            ax.legend()
    fig.tight_layout()
    fig.savefig(bench.out / "curves.png", dpi=110)
    plt.close(fig)


def print_table(bench: RLBench, results: dict[str, Any]) -> None:
    sac = results["summary"]
    held = ", VLC held from the first success" if bench.vlc_after_success == "hold" else ""
    print(f"\n## SAC ({' x '.join(map(str, sac['sac_hidden']))}, {sac['sac']}{held}) success rate after {bench.steps} env steps "
          f"({bench.eval_episodes} eval episodes each): final, mean over finished seeds [95% t-interval] / best / "
          f"steps to sparse's final success / to 50% / median first success (seeds)")  # fmt: skip
    planner = " | the critic's optimum / critic+sparse's / sparse's succeeds (pairs)" if bench.optimum else ""
    print("| task (critic, offline alignment) | " + " | ".join(bench.rewards) + planner + " |")
    print("|---|" + "---|" * (len(bench.rewards) + bool(bench.optimum)))
    for task, rows in results["summary"]["tasks"].items():
        cells = []
        for reward in bench.rewards:
            row = rows["rewards"][reward]
            if row is None:
                cells.append("n/a")
                continue
            low, high = row["final_ci95"]
            reach, half = (
                ("-" if row.get(k) is None else f"{row[k]}") for k in ("steps_to_sparse_final", "steps_to_half")
            )
            firsts = [s for s in row.get("first_success_steps", []) if s is not None]
            first = f"{statistics.median(firsts):g}" if len(firsts) * 2 > row["seeds"] else "-"  # most seeds: a median
            cells.append(f"{row['final']:.0%} [{low:.0%}, {high:.0%}] / {row['best']:.0%} / {reach} / {half} / {first} "
                         f"({row['seeds']})")  # fmt: skip
        if bench.optimum:
            o = rows.get("optimum") or {}
            shares = [f"{o[k]:.0%}" if o.get(k) is not None else "n/a" for k in OPTIMUM_FIGURES[:3]]
            cells.append(" / ".join(shares) + f" ({o.get('pairs', 0)})")
        alignment = "n/a" if rows["alignment"] is None else f"{rows['alignment']:.2f}"
        print(f"| {task} ({rows['critic']}, {alignment}) | " + " | ".join(cells) + " |")
    for task, rows in results["summary"]["tasks"].items():
        if rows.get("targets"):
            above = {True: "yes", False: "no", None: "n/a (one seed)"}[rows["targets"]["vlc_above_sparse"]]
            speedup = rows["targets"]["speedup_to_sparse_final"]
            halves = [
                f"{reward} " + ", ".join("-" if s is None else str(s) for s in row["steps_to_half_seeds"])
                for reward, row in rows["rewards"].items() if row and row.get("steps_to_half_seeds")
            ]  # fmt: skip
            print(f"{task}: VLC + sparse's final interval above sparse's: {above}; sparse's steps to its final / "
                  f"VLC + sparse's: {'n/a' if speedup is None else f'{speedup:g} x'}; each seed's steps to 50%: "
                  + "; ".join(halves))  # fmt: skip
    rates = ", ".join(f"{name} {p['steps_per_s']:.1f}" + (f" ({p['ms_per_step']['update']:.1f})" if "update" in p.get(
        "ms_per_step", {}) else "") for name, p in results["profiles"].items()) or "none"  # fmt: skip
    print(f"env steps/s per run (SAC update ms per step; vlc-actor's loop, profiles in results.json): {rates}")
    unfinished = ", ".join(f"{u['run']} (to step {u['curve'][-1][0]})" for u in results["unfinished"]) or "none"
    print(f"curves: {bench.out / 'curves.png'}; wall {results['wall_s']} s; failed runs: {results['failed'] or 'none'}; "
          f"unfinished (left out): {unfinished}")  # fmt: skip
