"""Shared fixtures. The bus ones: real Zenoh sessions on loopback (multicast off), a tiny
random critic served by a real CriticServer, and a test actor. Heavy imports stay inside the
fixtures, so tests that need neither torch nor the bus do not pay for them."""

import os

# Headless rendering for every test that touches MuJoCo; set before anything imports it.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


import queue
import time
import types

import numpy as np
import pytest
import zenoh

from vlc_client import keys, reward_client, server_process
from vlc_client.bus import BusConfig, free_loopback_endpoint, open_session
from vlc_client.proto import Error, Observation, Reward

NS = "test"
CAPTION = "open the drawer"


@pytest.fixture
def endpoint():
    return free_loopback_endpoint()


@pytest.fixture
def sessions(endpoint):
    """(server side, actor side): two peers, the second connected to the first."""
    server_side = open_session(BusConfig(listen=(endpoint,)))
    actor_side = open_session(BusConfig(connect=(endpoint,)))
    yield server_side, actor_side
    actor_side.close()
    server_side.close()


TINY_RENDER = {"width": 32, "height": 32}  # the frames of the tests' tiny models


def tiny_config(model=None, **fields):
    """The CheckpointConfig of an in-memory test model (`model`: its ModelConfig, tiny by default)."""
    from vlc_client.render_spec import RenderSpec
    from vlc_service.checkpoint_files import CheckpointConfig
    from vlc_service.model import ModelConfig

    return CheckpointConfig(model=model or ModelConfig.tiny(), render=RenderSpec.from_dict(TINY_RENDER), **fields)


def tiny_model(seed=0, version="vlc-tiny000000", cls=None):
    """A LoadedModel around a tiny random critic (`cls`: a Critic subclass, for injected faults)."""
    import torch

    from vlc_service.model import Critic, ModelConfig
    from vlc_service.streaming import LoadedModel

    torch.manual_seed(seed)
    return LoadedModel((cls or Critic)(ModelConfig.tiny()), version, tiny_config())


def frames(n, seed=0, size=32):
    return np.random.default_rng(seed).integers(0, 256, (n, size, size, 3), dtype=np.uint8)


@pytest.fixture
def serve(sessions):
    """serve(model=..., **kwargs) -> a started CriticServer on the server-side session."""
    from vlc_service.server import CriticServer

    started = []

    def start(model=None, **kwargs):
        kwargs.setdefault("namespace", NS)
        kwargs.setdefault("server_id", f"test-server-{len(started)}")
        kwargs.setdefault("follow_models", False)
        server = CriticServer(sessions[0], model or tiny_model(), **kwargs).start()
        started.append(server)
        wait_for_server(sessions[1], kwargs["server_id"], namespace=kwargs["namespace"])
        return server

    yield start
    for server in started:
        server.close()


def wait_for_server(session, server_id, timeout=5.0, namespace=NS):
    """Until the liveliness token of server `server_id` of `namespace` is visible on `session`."""
    try:
        server_process.wait_for_server(session, namespace, server_id=server_id, timeout=timeout)
    except server_process.ServerNotUp as err:
        raise AssertionError(f"server {server_id} never showed its liveliness token: {err}") from None


class Actor:
    """Publishes observations and collects whatever the server answers, in arrival order."""

    def __init__(self, session, actor_id="actor-0"):
        self.session, self.actor_id = session, actor_id
        self.inbox: queue.Queue = queue.Queue()
        # One subscription for both kinds: Zenoh orders samples within a subscription only.
        self._subs = [
            session.declare_subscriber(
                keys.answers(NS, actor_id), self._on_answer, allowed_origin=zenoh.Locality.REMOTE
            )
        ]
        # BLOCK as a real actor: Zenoh's default (DROP) may drop a burst of frames under congestion.
        self._pub = session.declare_publisher(keys.obs(NS, actor_id), congestion_control=zenoh.CongestionControl.BLOCK)
        time.sleep(0.1)  # let the subscriptions reach the server

    def _on_answer(self, sample):
        kind = keys.kind_of(str(sample.key_expr))
        if kind in ("reward", "error"):
            self.inbox.put(_parse(Reward if kind == "reward" else Error, sample))

    def observation(self, episode, step, frame, caption=CAPTION, last=False) -> Observation:
        return reward_client.observation(self.actor_id, episode, step, frame, caption, last)

    def send(self, episode, step, frame, caption=CAPTION, last=False):
        self.send_raw(self.observation(episode, step, frame, caption, last).SerializeToString())

    def send_raw(self, payload: bytes):
        self._pub.put(payload)

    def answers(self, n, timeout=10.0):
        got, deadline = [], time.monotonic() + timeout
        while len(got) < n:
            try:
                got.append(self.inbox.get(timeout=max(0.0, deadline - time.monotonic())))
            except queue.Empty:
                raise AssertionError(f"{self.actor_id}: {len(got)} of {n} answers within {timeout} s: {got}") from None
        return got

    def nothing_more(self, wait=0.3):
        time.sleep(wait)
        return self.inbox.empty()

    def close(self):
        for entity in self._subs + [self._pub]:
            entity.undeclare()


def _parse(cls, sample):
    message = cls()
    message.ParseFromString(sample.payload.to_bytes())
    return message


# Tiny random CLIPs, each saved in its library's own format (nothing is downloaded): what a
# user's local open_clip directory or transformers snapshot looks like, 32 px, 16-d embeddings.
OPEN_CLIP_CFG = {
    "embed_dim": 16,
    "vision_cfg": {"image_size": 32, "layers": 2, "width": 32, "patch_size": 8, "head_width": 16},
    "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 32, "heads": 2, "layers": 1},
}


def make_open_clip_dir(path, seed=0):
    """open_clip's Hugging Face layout: open_clip_config.json and open_clip_model.safetensors."""
    import json

    import open_clip
    import safetensors.torch
    import torch
    from open_clip.constants import HF_CONFIG_NAME, HF_SAFE_WEIGHTS_NAME
    from open_clip.push_to_hf_hub import save_config_for_hf

    path.mkdir(parents=True, exist_ok=True)
    (path / HF_CONFIG_NAME).write_text(json.dumps({"model_cfg": OPEN_CLIP_CFG}))
    torch.manual_seed(seed)
    model = open_clip.create_model(f"local-dir:{path}")  # random: the directory has no weights yet
    safetensors.torch.save_file(model.state_dict(), str(path / HF_SAFE_WEIGHTS_NAME))
    save_config_for_hf(model, path / HF_CONFIG_NAME, OPEN_CLIP_CFG)
    return path


def make_transformers_clip_dir(path, seed=0):
    """A transformers snapshot: CLIPModel.save_pretrained and a CLIPTokenizer over a letter vocabulary."""
    import json
    import string

    import torch
    from transformers import CLIPConfig, CLIPModel, CLIPTokenizer

    path.mkdir(parents=True, exist_ok=True)
    vocab = {"<|startoftext|>": 0, "<|endoftext|>": 1}
    for c in string.ascii_lowercase + string.digits:
        vocab[c], vocab[c + "</w>"] = len(vocab), len(vocab) + 1
    (path / "vocab.json").write_text(json.dumps(vocab))
    (path / "merges.txt").write_text("#version: 0.2\n")
    CLIPTokenizer(str(path / "vocab.json"), str(path / "merges.txt")).save_pretrained(path)
    text = dict(hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=2,
                vocab_size=len(vocab), max_position_embeddings=77, bos_token_id=0, eos_token_id=1, pad_token_id=1)  # fmt: skip
    vision = dict(hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=2, image_size=32,
                  patch_size=8)  # fmt: skip
    torch.manual_seed(seed)
    CLIPModel(CLIPConfig(text_config=text, vision_config=vision, projection_dim=16)).save_pretrained(path)
    return path


@pytest.fixture(scope="session")
def clip_dirs(tmp_path_factory):
    """{"open_clip": dir, "transformers": dir}: one tiny random CLIP per library, for the session."""
    root = tmp_path_factory.mktemp("tiny-clips")
    return {"open_clip": make_open_clip_dir(root / "open_clip"),
            "transformers": make_transformers_clip_dir(root / "transformers")}  # fmt: skip


@pytest.fixture
def kit():
    """The helpers above, for test modules (conftest is not importable under --import-mode=importlib)."""
    return types.SimpleNamespace(
        Actor=Actor,
        CAPTION=CAPTION,
        NS=NS,
        TINY_RENDER=TINY_RENDER,
        frames=frames,
        make_open_clip_dir=make_open_clip_dir,
        make_transformers_clip_dir=make_transformers_clip_dir,
        tiny_config=tiny_config,
        tiny_model=tiny_model,
        wait_for_server=wait_for_server,
    )


@pytest.fixture(scope="module")
def reach_start():
    """reach-v3 reset to one scene, afresh at each call: () -> (env, first observation). Real Meta-World."""
    from vlc_client.sim.env import Scene, SceneBank, bare_env, reset_to_scene

    bank, env = SceneBank(), bare_env("reach-v3")
    scene = Scene.numbered("reach-v3", 0, 2)
    return lambda: (env, reset_to_scene(env, bank, scene))
