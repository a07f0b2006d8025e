"""`vlc-bench actor`: environment steps per second of one vlc-actor, by reward mode.

The actor's loop as `vlc-actor` runs it (random actions, so that SAC's updates, a cost of
their own measured separately, do not hide the reward path): `sparse` (no camera, no
critic), `vlc` waiting for each reward, and `vlc --pipeline N`. A real `vlc-server`
subprocess with the given checkpoint answers on loopback; one torch thread each. Also: what
a rendered frame costs, so the share of rendering in a vlc step is known, and what one SAC
update costs.
"""

from __future__ import annotations

import pathlib
import statistics
import subprocess
import tempfile
import time
from typing import TYPE_CHECKING, Any

from vlc_client.bus import BusConfig, free_loopback_endpoint
from vlc_client.server_process import start_server, wait_for_server_at
from vlc_client.signals import stop_processes
from vlc_service import checkpoint
from vlc_trainer.bench.options import ActorBench
from vlc_trainer.bench.results import write_json

if TYPE_CHECKING:  # Meta-World comes with it: imported when a run needs it
    from vlc_client.actor.task_env import TaskEnv

NS = "bench"


def steps_per_s(args) -> float:
    from vlc_client.actor.cli import main

    started = time.perf_counter()
    main(args)
    return args.total_steps / (time.perf_counter() - started)


def run(bench: ActorBench) -> dict[str, Any]:
    from vlc_client.actor.task_env import TaskEnv

    endpoint = free_loopback_endpoint()
    server = start_server(
        ["--checkpoint", str(bench.checkpoint), "--listen", endpoint, "--namespace", NS, "--threads", "1",
         "--no-follow-models", "--log-level", "warning"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip
    results: dict[str, Any] = {"task": bench.task, "steps": bench.steps, "rows": []}
    try:
        wait_for_server_at(endpoint, NS, server, timeout=120)
        results["rows"] = rows_by_reward(bench, endpoint)
        env = TaskEnv(bench.task, 0, bench.episode_steps)
        results["render_ms"] = render_ms(bench, env)
        results["sac_update_ms"] = sac_update_ms(env)
    finally:
        stop_processes([server])
    print_table(results)
    write_json(bench.json_out, results)
    return results


def rows_by_reward(bench: ActorBench, endpoint: str) -> list[dict[str, Any]]:
    """The actor's median steps/s per reward mode, the server and its caches warmed first."""
    from vlc_client.actor.options import Args

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        common = dict(task=bench.task, total_steps=bench.steps, learning_starts=bench.steps,
                      max_episode_steps=bench.episode_steps, eval_every=0, eval_episodes=0,
                      namespace=NS, bus=BusConfig(connect=(endpoint,)), server_wait_s=120)  # fmt: skip
        modes = {
            "sparse": dict(reward="sparse"),
            "vlc, blocking": dict(reward="vlc"),
            f"vlc, pipelined ({bench.pipeline})": dict(reward="vlc", pipeline=bench.pipeline),
        }
        steps_per_s(Args(**common, reward="vlc", out=pathlib.Path(tmp) / "warm"))  # server and caches warm
        for name, mode in modes.items():
            rates = [
                steps_per_s(Args(**common, **mode, out=pathlib.Path(tmp) / f"{name}-{r}")) for r in range(bench.repeats)
            ]
            rows.append({"mode": name, "steps_per_s": round(statistics.median(rates), 1)})
            print(f"  {name}: {rows[-1]['steps_per_s']} steps/s", flush=True)
    return rows


def render_ms(bench: ActorBench, env: TaskEnv) -> float:
    """One frame rendered as the served model was trained (its checkpoint's render spec): the
    median ms over --repeats runs of 50, after one to warm up."""
    from vlc_client.reward_env import metaworld_camera

    env.set_scene(0)
    env.env.reset()
    camera = metaworld_camera(env.env, checkpoint.read_config(bench.checkpoint).render)
    camera()
    times = []
    for _ in range(bench.repeats):
        started = time.perf_counter()
        for _ in range(50):
            camera()
        times.append((time.perf_counter() - started) / 50 * 1000)
    camera.close()
    return round(statistics.median(times), 2)


def sac_update_ms(env: TaskEnv) -> float:
    """One SAC update (batch 256) at the default config, in ms, averaged over 50 after one."""
    import numpy as np

    from vlc_client.actor.sac import SAC, ReplayBuffer, SACConfig

    space = env.env.action_space
    agent = SAC(39, 4, space.low, space.high, SACConfig(), seed=0)
    buffer = ReplayBuffer(39, 4, 1000)
    for _ in range(1000):
        buffer.add(np.zeros(39), space.sample(), 0.0, np.zeros(39), False)
    agent.update(buffer.sample(256))
    started = time.perf_counter()
    for _ in range(50):
        agent.update(buffer.sample(256))
    return round((time.perf_counter() - started) / 50 * 1000, 2)


def print_table(results: dict[str, Any]) -> None:
    print(f"\n## actor env steps/s ({results['task']}, random actions, {results['steps']} steps per run; medians)")
    print("| reward | env steps/s | ms per step | rendering share |")
    print("|---|---|---|---|")
    for row in results["rows"]:
        ms = 1000 / row["steps_per_s"]
        share = "-" if row["mode"] == "sparse" else f"{results['render_ms'] / ms:.0%}"
        print(f"| {row['mode']} | {row['steps_per_s']} | {ms:.2f} | {share} |")
    print(f"one rendered frame: {results['render_ms']} ms; one SAC update (batch 256, 3 x 400): "
          f"{results['sac_update_ms']} ms")  # fmt: skip
