"""The HTTP peer of vlc-bench serve: a real uvicorn server process, real HTTP, the bus's numbers."""

import http.client

import numpy as np
import pytest
import torch

from vlc_client.bus import free_loopback_endpoint
from vlc_service import checkpoint
from vlc_service.model import Critic, ModelConfig
from vlc_service.streaming import LoadedModel
from vlc_trainer.bench.serve_actors import CAPTION
from vlc_trainer.bench.serve_http import HTTPActor, HTTPPeer, run_http_actors


@pytest.fixture(scope="module")  # one server process (about 7 s to start) for the module: no test changes it
def peer(tmp_path_factory):
    tmp_path = tmp_path_factory.mktemp("peer")
    torch.manual_seed(0)
    checkpoint.save(tmp_path / "tiny", Critic(ModelConfig.tiny()), extra={"render": {"width": 32, "height": 32}})
    port = int(free_loopback_endpoint().rsplit(":", 1)[1])
    server = HTTPPeer(str(tmp_path / "tiny"), port, threads=1)
    yield server, tmp_path / "tiny"
    server.close()


def assert_the_bus_scores(port, directory):
    """A 20-step episode through the peer at `port` scores as the bus streams it."""
    model, config = checkpoint.load(directory)
    frames = np.random.default_rng(0).integers(0, 256, (20, 32, 32, 3), dtype=np.uint8)
    actor = HTTPActor(port, model.config.max_frames)
    latencies = actor.episode(frames, 20)
    actor.close()
    streamed = LoadedModel(model, config.version, config).score_video(frames, CAPTION)  # (20,): the bus's scores
    np.testing.assert_allclose(actor.scores, streamed, rtol=1e-4, atol=1e-4)
    assert len(latencies) == 20 and min(latencies) > 0


def test_the_peer_gives_the_score_the_bus_gives_for_each_step(peer):
    server, directory = peer
    assert_the_bus_scores(server.port, directory)


def test_concurrent_and_pipelined_actors_are_all_answered_and_a_bad_body_is_refused(peer):
    server, _ = peer
    frames = np.random.default_rng(1).integers(0, 256, (16, 32, 32, 3), dtype=np.uint8)
    latencies, rate = run_http_actors(server.port, 12, frames, n=3, steps=8, depth=2)
    assert len(latencies) == 3 * 8 and rate > 0
    connection = http.client.HTTPConnection("127.0.0.1", server.port, timeout=10)
    connection.request("POST", "/score?caption=x", body=b"\x00" * 10)
    assert connection.getresponse().status == 400


@pytest.mark.slow  # Ray starts its own cluster (about 30 s)
def test_the_ray_serve_peer_batches_and_gives_the_same_scores(tmp_path):
    pytest.importorskip("ray", reason="Ray Serve is not in the dev lock; the trainer's peers extra brings it")
    torch.manual_seed(0)
    checkpoint.save(tmp_path / "tiny", Critic(ModelConfig.tiny()), extra={"render": {"width": 32, "height": 32}})
    port = int(free_loopback_endpoint().rsplit(":", 1)[1])
    server = HTTPPeer(str(tmp_path / "tiny"), port, threads=1, module="vlc_trainer.bench.serve_ray")
    try:
        assert_the_bus_scores(port, tmp_path / "tiny")
        frames = np.random.default_rng(0).integers(0, 256, (20, 32, 32, 3), dtype=np.uint8)
        latencies, rate = run_http_actors(port, 12, frames, n=4, steps=10, depth=2)  # batched across actors
        assert len(latencies) == 40 and rate > 0
    finally:
        server.close()


def test_a_peer_whose_packages_are_missing_names_the_extra_that_brings_them():
    import importlib.util

    from vlc_trainer.bench.options import ServeBench

    if importlib.util.find_spec("ray") is not None:
        pytest.skip("Ray is installed here")
    with pytest.raises(ValueError, match=r"--peers ray needs ray, the trainer's peers extra: .*trainer\[peers\]"):
        ServeBench(peers=("ray",))
    assert ServeBench(peers=("http",)).peers == ("http",)  # in the dev lock
