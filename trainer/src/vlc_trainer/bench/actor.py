"""`vlc-bench actor`: environment steps per second of one vlc-actor, by reward mode.

The actor's loop as `vlc-actor` runs it (random actions, so that SAC's updates, a cost of
their own measured separately, do not hide the reward path): `sparse` (no camera, no
critic), `vlc` waiting for each reward, and `vlc --pipeline N`. A real `vlc-server`
subprocess with the given checkpoint answers on loopback; one torch thread each. Also: what
a rendered frame costs, so the share of rendering in a vlc step is known, and what one SAC
update costs. With `--vec-envs`, also what a user's vector env does: `gymnasium.make_vec` of
`vlc/TASK` with N sub-envs (async, spawned) against the one server, beside `make_env`'s
sub-envs without a reward (physics only), so the reward's share of a step is known.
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
from vlc_service.server.cli import private_server_flags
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
        private_server_flags(bench.checkpoint, endpoint, NS, threads=1),
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip
    results: dict[str, Any] = {"task": bench.task, "steps": bench.steps, "rows": []}
    try:
        wait_for_server_at(endpoint, NS, server, timeout=120)
        results["rows"] = rows_by_reward(bench, endpoint)
        results["vec_rows"] = [vec_row(bench, endpoint, n) for n in bench.vec_envs]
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


def vec_rate(bench: ActorBench, n: int, **make: Any) -> float:
    """Env steps/s summed over the sub-envs of one make_vec (random actions), median of --repeats."""
    import gymnasium as gym

    import vlc_client.sim  # noqa: F401  (registers vlc/<task>)

    rates = []
    for _ in range(bench.repeats):
        envs = gym.make_vec(vector_kwargs={"context": "spawn"}, num_envs=n, vectorization_mode="async",
                            max_episode_steps=bench.episode_steps, **make)  # fmt: skip
        try:
            envs.reset(seed=0)
            steps = max(1, bench.steps // n)
            started = time.perf_counter()
            for _ in range(steps):
                envs.step(envs.action_space.sample())
            rates.append(steps * n / (time.perf_counter() - started))
        finally:
            envs.close()
    return round(statistics.median(rates), 1)


def vec_row(bench: ActorBench, endpoint: str, n: int) -> dict[str, Any]:
    """make_vec of vlc/TASK x n against the server, and of make_env(TASK) x n (no reward, no frame)."""
    import gymnasium as gym

    from vlc_client.sim.env import make_env

    rewarded = vec_rate(bench, n, id=f"vlc/{bench.task}", connect=endpoint, namespace=NS)
    physics_id = f"vlc-bench/{bench.task}"
    if physics_id not in gym.registry:
        gym.register(id=physics_id, entry_point=make_env, kwargs={"task": bench.task})
    plain = vec_rate(bench, n, id=physics_id)
    row = {"envs": n, "steps_per_s": rewarded, "physics_steps_per_s": plain}
    print(f"  make_vec x {n}: {rewarded} steps/s rewarded, {plain} physics only", flush=True)
    return row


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
    if results.get("vec_rows"):
        print(
            "\n| gymnasium.make_vec, sub-envs (async) | env steps/s, rewarded | physics only | the reward's share of a step |"
        )
        print("|---|---|---|---|")
        for row in results["vec_rows"]:
            share = 1 - (1 / row["physics_steps_per_s"]) / (1 / row["steps_per_s"])
            print(f"| {row['envs']} | {row['steps_per_s']} | {row['physics_steps_per_s']} | {share:.0%} |")
