"""The README's "reward your own env" examples run as written, against a real server on loopback."""

import math
import pathlib
import re

from vlc_client.render_spec import RenderSpec

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def python_blocks(text: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_the_reward_your_own_env_example_gets_a_reward(serve, kit, endpoint, capsys):
    (example,) = [b for b in python_blocks(README.read_text()) if "VLCRewardEnv" in b]
    model = kit.tiny_model()
    model.config = model.config.replace(
        render=RenderSpec.from_dict({"camera": "corner", "width": 32, "height": 32})
    )  # the tiny model's frames
    serve(model, namespace="default", server_id="readme")
    assert "tcp/127.0.0.1:7447" in example  # the default endpoint; here the test's own
    exec(compile(example.replace("tcp/127.0.0.1:7447", endpoint), str(README), "exec"), {})
    reward, raw = map(float, capsys.readouterr().out.split())
    assert math.isfinite(reward) and raw != 0.0  # step 1's frame moved: score_1 - score_0 from the critic


def test_the_one_line_gymnasium_example_gets_a_scaled_reward(serve, kit, endpoint):
    (example,) = [b for b in python_blocks(README.read_text()) if "gymnasium.make" in b]
    model = kit.tiny_model()
    model.config = model.config.replace(render=RenderSpec.from_dict({"camera": "corner", "width": 32, "height": 32}))
    serve(model, namespace="default", server_id="readme-gym")
    assert "tcp/127.0.0.1:7447" in example
    scope = {}
    exec(compile(example.replace("tcp/127.0.0.1:7447", endpoint), str(README), "exec"), scope)
    assert math.isfinite(scope["reward"]) and "vlc_reward" in scope["info"]
    scope["env"].close()
