"""The README's "reward your own env" examples run as written, against a real server on loopback."""

import math
import pathlib
import re

import numpy as np
import pytest

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def python_blocks(text: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_the_reward_your_own_env_example_gets_a_reward(serve, kit, endpoint, capsys):
    (example,) = [b for b in python_blocks(README.read_text()) if "VLCRewardEnv" in b]
    serve(kit.tiny_model(), namespace="default", server_id="readme")  # its render spec: corner, 32 px
    assert "tcp/127.0.0.1:7447" in example  # the default endpoint; here the test's own
    exec(compile(example.replace("tcp/127.0.0.1:7447", endpoint), str(README), "exec"), {})
    reward, raw = map(float, capsys.readouterr().out.split())
    assert math.isfinite(reward) and raw != 0.0  # step 1's frame moved: score_1 - score_0 from the critic


def test_the_one_line_gymnasium_example_gets_a_scaled_reward(serve, kit, endpoint):
    (example,) = [
        b for b in python_blocks(README.read_text()) if "gymnasium.make" in b and "stable_baselines3" not in b
    ]
    serve(kit.tiny_model(), namespace="default", server_id="readme-gym")
    assert "tcp/127.0.0.1:7447" in example
    scope = {}
    exec(compile(example.replace("tcp/127.0.0.1:7447", endpoint), str(README), "exec"), scope)
    assert math.isfinite(scope["reward"]) and "vlc_reward" in scope["info"]
    scope["env"].close()


@pytest.mark.slow  # SB3's SAC for 300 steps against the server (about half a minute)
def test_the_stable_baselines3_example_learns_from_the_critics_rewards(serve, kit, endpoint):
    (example,) = [b for b in python_blocks(README.read_text()) if "stable_baselines3" in b]
    serve(kit.tiny_model(), namespace="default", server_id="readme-sb3")
    assert "tcp/127.0.0.1:7447" in example
    scope = {}
    exec(compile(example.replace("tcp/127.0.0.1:7447", endpoint), str(README), "exec"), scope)
    model = scope["model"]
    assert model.num_timesteps == 300 and model._n_updates > 0  # it trained, past learning_starts
    rewards = model.replay_buffer.rewards[: model.replay_buffer.pos, 0]  # (300,)
    assert np.isfinite(rewards).all() and len(np.unique(rewards)) > 10  # the critic's, step by step
    scope["env"].close()
