"""`vlc-bench rl-speed`: env steps per wall-clock second of VLC + sparse runs, old settings vs new.

Each case is a real `vlc-bench rl` call (its own vlc-server, real vlc-actor processes) at a
small budget that keeps the protocol's proportions: 10% random steps before SAC's first
update, one evaluation step per training step. One run alone and two runs at once (the
summed rate: all their steps over the longest run's loop time), the settings interleaved
within each repeat so that a busier moment of the machine slows both alike.

"before" is what `vlc-bench rl` ran before the camera thread: the frame rendered in the
actor's loop between the env step and the SAC update. "after" is every current default.

Writes OUT/report.json (every case's rates and each run's profile: where a step's time went)
and, with --json-out, {"one_run": {"before": r, "after": r}, "two_runs": {...}} (medians).
"""

from __future__ import annotations

import dataclasses
import json
import statistics
from typing import Any

from vlc_trainer.bench.options import RLBench, RLSpeedBench
from vlc_trainer.bench.results import config_json, write_json

# What each name of --settings changes in vlc-bench rl; everything else is the same.
SETTINGS: dict[str, dict[str, Any]] = {"before": {"camera_thread": False}, "after": {}}
CASE_NAMES = {1: "one_run", 2: "two_runs"}


def rl_bench(config: RLSpeedBench, setting: str, runs: int, repeat: int) -> RLBench:
    return RLBench(
        tasks=(config.task,), rewards=("vlc",), seeds=runs, parallel=runs, checkpoint=config.checkpoint, sac=config.sac,
        resume=False, out=config.out / f"{setting}-{runs}-run-{repeat}", **dataclasses.asdict(config.protocol),
        **SETTINGS[setting],
    )  # fmt: skip


def settings_json(config: RLSpeedBench) -> dict[str, Any]:
    """The bench's settings as report.json records them: the protocol's fields beside the others."""
    nested = config_json(config)
    return {**{k: v for k, v in nested.items() if k != "protocol"}, **nested["protocol"]}


def summed_rate(profiles: dict[str, Any]) -> float:
    """All runs' env steps over the longest run's loop time (the runs start together)."""
    return sum(p["steps"] for p in profiles.values()) / max(p["wall_s"] for p in profiles.values())


def kept_cases(config: RLSpeedBench) -> dict[str, dict[str, list]]:
    """The cases an earlier call measured with the same run settings (--resume), else none."""
    path = config.out / "report.json"
    if not config.resume or not path.exists():
        return {}
    earlier = json.loads(path.read_text())
    ignored = {"repeats", "settings", "runs", "json_out", "report_only", "resume"}
    mine = {k: v for k, v in settings_json(config).items() if k not in ignored}
    if {k: v for k, v in earlier["config"].items() if k not in ignored} != mine or earlier["settings"] != SETTINGS:
        raise ValueError(f"{path} was measured with other settings: use another --out, or --no-resume")
    return earlier["cases"]


def write_report(config: RLSpeedBench, cases: dict[str, dict[str, list]]) -> dict[str, Any]:
    """OUT/report.json: every case's repeats (rates, profiles) and the median rate of each."""
    medians = {
        runs: {setting: statistics.median(r["steps_per_s"] for r in repeats) for setting, repeats in by_setting.items()}
        for runs, by_setting in cases.items()
    }
    report = {"config": settings_json(config), "settings": SETTINGS, "cases": cases, "medians": medians}
    write_json(config.out / "report.json", report)
    return report


def measure(config: RLSpeedBench, setting: str, runs: int, repeat: int) -> dict[str, Any]:
    """One case: a vlc-bench rl call; the summed rate, each run's profile, the server's CPU per step."""
    from vlc_trainer.bench import rl

    bench = rl_bench(config, setting, runs, repeat)
    print(f"rl-speed: {setting}, {runs} run(s) at a time, repeat {repeat + 1}/{config.repeats}", flush=True)
    results = rl.run(bench)
    if results["failed"] or len(results["profiles"]) != runs:
        raise RuntimeError(f"a run of {bench.out} failed or left no profile: see its logs there")
    steps = sum(p["steps"] for p in results["profiles"].values())
    server_cpu = sum(s for s in results["servers_cpu_s"] if s is not None)
    return {
        "steps_per_s": round(summed_rate(results["profiles"]), 3), "profiles": results["profiles"],
        "server_cpu_ms_per_step": round(1e3 * server_cpu / steps, 3),
    }  # fmt: skip


def run(config: RLSpeedBench) -> dict[str, Any]:
    if config.report_only:
        if not (config.out / "report.json").exists():
            raise ValueError(
                f"no {config.out / 'report.json'} to report from: run vlc-bench rl-speed --out {config.out}"
            )
        report = json.loads((config.out / "report.json").read_text())
    else:
        cases = kept_cases(config)
        for repeat in range(config.repeats):
            for runs in config.runs:
                for setting in config.settings:
                    done = cases.setdefault(f"{runs}", {}).setdefault(setting, [])
                    if len(done) <= repeat:  # else measured by an earlier call with the same settings
                        done.append(measure(config, setting, runs, repeat))
                        write_report(config, cases)  # as it goes: a stopped bench keeps what it measured
        report = write_report(config, cases)
    cases, medians = report["cases"], report["medians"]
    if config.json_out:
        write_json(config.json_out, {CASE_NAMES.get(int(n), f"{n}_runs"): m for n, m in medians.items()})
    print_tables(config, cases, medians)
    return report


LOOP_PARTS = ("act", "step", "update", "eval", "new_episode", "other")
STEP_PARTS = ("env", "render", "camera_wait", "send", "reward_wait")


def profile_rows(profile: dict[str, Any]) -> dict[str, float | None]:
    """One run's profile as the rows of the table: ms per env step by part, then the rest."""
    loop, inside = profile["ms_per_step"], profile.get("critic_step_ms_per_step", {})
    rows: dict[str, float | None] = {f"loop: {k}": loop.get(k) for k in LOOP_PARTS}
    rows.update({f"within step: {k}": inside.get(k) for k in STEP_PARTS})
    rows["camera thread: render, ms per frame"] = profile.get("camera_thread", {}).get("render_ms")
    rows["server: wall time per answer (queue, tower, head)"] = profile.get("server_ms_per_answer")
    rows["bus: round trip per answer"] = profile.get("round_trip_ms_per_answer")
    rows["actor process CPU, ms per step"] = profile.get("cpu_ms_per_step")
    rows["this run's env steps/s"] = profile.get("steps_per_s")
    return rows


def print_tables(config: RLSpeedBench, cases: dict, medians: dict) -> None:
    print(f"\n## Env steps per second, VLC + sparse on {config.task}, {config.protocol.steps} steps per run "
          f"(median of {config.repeats})")  # fmt: skip
    print("| runs at a time | " + " | ".join(config.settings) + " | after / before |")
    print("|---|" + "---|" * (len(config.settings) + 1))
    for runs, by_setting in medians.items():
        ratio = by_setting["after"] / by_setting["before"] if {"before", "after"} <= by_setting.keys() else None
        cells = " | ".join(f"{by_setting[s]:.2f}" for s in config.settings)
        print(f"| {runs} | {cells} | {'-' if ratio is None else f'{ratio:.2f} x'} |")
    columns = [(f"{runs} run(s), {setting}", next(iter(repeats[0]["profiles"].values())))
               for runs, by_setting in cases.items() for setting, repeats in by_setting.items()]  # fmt: skip
    print("\n## Where a step's time goes: wall ms per env step (seed 0's run of the first repeat)")
    print("| part | " + " | ".join(name for name, _ in columns) + " |")
    print("|---|" + "---|" * len(columns))
    tables = [profile_rows(profile) for _, profile in columns]
    firsts = [repeats[0] for by_setting in cases.values() for repeats in by_setting.values()]
    for table, first in zip(tables, firsts, strict=True):
        table["server process CPU, ms per env step (all its runs')"] = first.get("server_cpu_ms_per_step")
    for row in tables[0]:
        cells = ["-" if t[row] is None else f"{t[row]:.1f}" for t in tables]
        print(f"| {row} | " + " | ".join(cells) + " |")
