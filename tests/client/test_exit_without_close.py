"""A user's script that forgets `close()` still exits, quietly, and Ctrl-C stops a training
run at once: each way to hold a connection, and SB3's SAC and the single-file example, as real
subprocesses against a real server on loopback (in this process), under a timeout.

Zenoh runs Python callbacks on non-daemon threads that live as long as their session, and a
GL context freed while the interpreter tears down prints EGL tracebacks (vlc_client.bus and
vlc_client.sim.render close both at exit)."""

import os
import pathlib
import queue
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest

SCRIPTS = {
    "gymnasium.make": """
        env = gymnasium.make("vlc/reach-v3", connect=ENDPOINT, namespace=NS)
        env.reset(seed=0)
        env.step(env.action_space.sample())
    """,
    "make_vec sync": """
        envs = gymnasium.make_vec("vlc/reach-v3", num_envs=2, vectorization_mode="sync", connect=ENDPOINT, namespace=NS)
        envs.reset(seed=0)
        envs.step(envs.action_space.sample())
    """,
    "make_vec async": """
        envs = gymnasium.make_vec("vlc/reach-v3", num_envs=2, vectorization_mode="async", connect=ENDPOINT,
                                  namespace=NS, vector_kwargs={"context": "spawn"})
        envs.reset(seed=0)
        envs.step(envs.action_space.sample())
    """,
    "VLCRewardEnv": """
        from vlc_client.bus import BusConfig, open_session
        from vlc_client.render_spec import RenderSpec
        from vlc_client.reward_client import RewardClient
        from vlc_client.reward_env import VLCRewardEnv, metaworld_camera
        from vlc_client.sim.env import make_env

        client = RewardClient(open_session(BusConfig(connect=(ENDPOINT,))), "arm-0", NS)
        base = make_env("reach-v3", 0)
        env = VLCRewardEnv(base, client, "reach the goal", render=metaworld_camera(base, RenderSpec.served_in(client.status())))
        env.reset(seed=0)
        env.step(env.action_space.sample())
    """,
    "RewardClient": """
        from vlc_client.bus import BusConfig, open_session
        from vlc_client.reward_client import RewardClient

        client = RewardClient(open_session(BusConfig(connect=(ENDPOINT,))), "arm-0", NS)
        assert client.status() is not None
    """,
    "open_session": """
        from vlc_client.bus import BusConfig, open_session

        session = open_session(BusConfig(connect=(ENDPOINT,)))
        subscriber = session.declare_subscriber("vlc/**", lambda sample: None)
    """,
}


# The vector envs start Meta-World twice (and the async one spawns two interpreters): slow tier.
WAYS = [pytest.param(way, marks=pytest.mark.slow) if way.startswith("make_vec") else way for way in sorted(SCRIPTS)]


@pytest.mark.parametrize("way", WAYS)
def test_a_script_that_never_closes_exits_by_itself_without_tracebacks(way, serve, kit, endpoint, tmp_path):
    serve(kit.tiny_model())
    script = tmp_path / "user.py"
    body = textwrap.indent(textwrap.dedent(SCRIPTS[way]), "    ")
    script.write_text(
        f"import gymnasium\nimport vlc_client.sim\nENDPOINT, NS = {endpoint!r}, {kit.NS!r}\n\n"
        f"if __name__ == '__main__':  # the async vector env spawns workers that import this file\n{body}"
        "    print('end of script', flush=True)\n"
    )
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    try:
        done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=60, env=env)
    except subprocess.TimeoutExpired as err:
        pytest.fail(f"{way}: still running 60 s after its last line (stdout {err.stdout!r})")
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.strip() == "end of script"
    assert "Traceback" not in done.stderr and "Exception ignored" not in done.stderr, done.stderr[-3000:]


SB3_LEARN = """
import gymnasium, vlc_client.sim
from stable_baselines3 import SAC

env = gymnasium.make("vlc/reach-v3", connect={endpoint!r}, namespace={ns!r}, max_episode_steps=20)
model = SAC("MlpPolicy", env, learning_starts=30, batch_size=32, verbose=1)
model.learn(total_timesteps=100_000, log_interval=1)
"""
EXAMPLE = pathlib.Path(__file__).resolve().parents[2] / "examples" / "sac_single_file.py"


@pytest.mark.slow  # each: a SAC run started, then interrupted (about 15 s here)
@pytest.mark.parametrize("run", ["sb3", "single-file example"])
def test_ctrl_c_stops_a_training_run_at_once_with_no_trace_of_the_bus_threads(run, serve, kit, endpoint, tmp_path):
    serve(kit.tiny_model())
    if run == "sb3":
        script = tmp_path / "learn.py"
        script.write_text(SB3_LEARN.format(endpoint=endpoint, ns=kit.NS))
        argv = [sys.executable, str(script)]
    else:
        argv = [sys.executable, str(EXAMPLE), "--connect", endpoint, "--namespace", kit.NS, "--total-steps", "100000",
                "--learning-starts", "30", "--episode-steps", "20", "--batch-size", "32"]  # fmt: skip
    # SIGINT as a terminal's Ctrl-C finds it: a suite started in the background (nohup, `cmd &`)
    # inherits SIGINT ignored, and Python then installs no KeyboardInterrupt handler at all.
    process = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
                               env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "PYTHONUNBUFFERED": "1"})  # fmt: skip
    lines, deadline = queue.Queue(), time.monotonic() + 120
    threading.Thread(target=lambda: [lines.put(line) for line in process.stdout], daemon=True).start()
    episodes = 0
    while episodes < 3:  # episodes finished (SB3's log table, or the example's lines): SAC is updating
        assert time.monotonic() < deadline and process.poll() is None, process.stderr.read()[-3000:]
        try:
            episodes += lines.get(timeout=1).startswith(("| time/", "step "))
        except queue.Empty:
            pass
    process.send_signal(signal.SIGINT)
    sent = time.monotonic()
    try:
        _, err = process.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        process.kill()
        pytest.fail(f"{run}: still running 30 s after SIGINT")
    print(f"{run}: exited {time.monotonic() - sent:.2f} s after SIGINT")
    assert process.returncode != 0 and err.rstrip().endswith("KeyboardInterrupt"), err[-3000:]
    assert err.count("Traceback") == 1, err[-3000:]  # the main thread's, nothing from a bus or camera thread
    assert "Exception in thread" not in err and "Exception ignored" not in err, err[-3000:]
