"""A user's script that forgets `close()` still exits, quietly: each way to hold a connection,
as a real subprocess against a real server on loopback (in this process), under a timeout.

Zenoh runs Python callbacks on non-daemon threads that live as long as their session, and a
GL context freed while the interpreter tears down prints EGL tracebacks (vlc_client.bus and
vlc_client.sim.render close both at exit)."""

import os
import subprocess
import sys
import textwrap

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


@pytest.mark.parametrize("way", sorted(SCRIPTS))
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
