"""Hot-swap over the bus: announced checkpoints are fetched, verified, loaded; bad ones are refused."""

import hashlib
import json
import logging
import time

import pytest
import torch

from vlc_client import keys
from vlc_client.proto import Reward, Status
from vlc_service import checkpoint, checkpoint_bus
from vlc_service.model import Critic, ModelConfig
from vlc_service.server import CriticServer
from vlc_service.streaming import LoadedModel


def saved(tmp_path, seed, name, config=None):
    torch.manual_seed(seed)
    model = Critic(config or ModelConfig.tiny())
    checkpoint.save(tmp_path / name, model, extra={"render": {"camera": "corner", "width": 32, "height": 32}})
    return tmp_path / name


def loaded(path):
    model, config = checkpoint.load(path)
    return LoadedModel(model, config.version, config)


def status(session, ns):
    (reply,) = [r.ok for r in session.get(keys.status(ns), timeout=5)]
    return Status.FromString(reply.payload.to_bytes())


def wait_for_version(session, ns, version, timeout=10.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if status(session, ns).model_version == version:
            return
        time.sleep(0.05)
    raise AssertionError(f"server never switched to {version}: still {status(session, ns).model_version}")


def wait_for_rejection(caplog, timeout=10.0):
    """The one "rejected checkpoint" log line of the server, waited for."""
    deadline = time.monotonic() + timeout
    while not any("rejected checkpoint" in r.getMessage() for r in caplog.records):
        assert time.monotonic() < deadline, "no rejection logged"
        time.sleep(0.05)
    (rejection,) = [r.getMessage() for r in caplog.records if "rejected checkpoint" in r.getMessage()]
    return rejection


def assert_still_serving(actor, kit, old):
    """A new episode is rewarded, by the model served before the refused one."""
    for t, frame in enumerate(kit.frames(3)):
        actor.send("e", t, frame)
    answers = actor.answers(3)
    assert all(isinstance(m, Reward) for m in answers)
    assert {m.model_version for m in answers} == {checkpoint.read_config(old).version}


@pytest.fixture
def two_checkpoints(tmp_path):
    return saved(tmp_path, 0, "old"), saved(tmp_path, 1, "new")


def test_a_new_checkpoint_serves_new_episodes_and_running_ones_keep_their_version(
    sessions, serve, kit, two_checkpoints
):
    old, new = two_checkpoints
    server = serve(loaded(old), follow_models=True)
    actor = kit.Actor(sessions[1])
    video = kit.frames(10)
    for t in range(4):
        actor.send("running", t, video[t])
    before = actor.answers(4)
    publisher = checkpoint_bus.CheckpointPublisher(sessions[1], kit.NS, chunk_size=4096)  # several chunks
    announce = publisher.publish(new)
    wait_for_version(sessions[1], kit.NS, announce.version)
    for t in range(4, 10):
        actor.send("running", t, video[t])
    for t in range(3):
        actor.send("fresh", t, video[t])
    after = actor.answers(9)
    old_version = checkpoint.read_config(old).version
    assert {m.model_version for m in before + after[:6]} == {old_version}  # mid-episode: unchanged
    assert {m.model_version for m in after[6:]} == {announce.version} != {old_version}
    assert [m.episode_id for m in after[6:]] == ["fresh"] * 3
    assert server.stats.swaps == 1
    publisher.close()


def corrupted(announce, data):
    """The same announcement, with one byte of the weights flipped in transit."""
    weights = bytearray(data[checkpoint.WEIGHTS_FILE])
    weights[len(weights) // 2] ^= 0xFF
    return {**data, checkpoint.WEIGHTS_FILE: bytes(weights)}


def garbage_weights(announce, data):
    """A publication that is self-consistent (sizes, sha256, version) but whose weights are not safetensors."""
    blob = b"\x80\x04 this would be a pickle" * 10
    announce.version = checkpoint.version_of(blob)
    config = json.loads(data[checkpoint.CONFIG_FILE])
    config["version"] = announce.version
    config_bytes = json.dumps(config).encode()
    announce.config_json = config_bytes.decode()
    files = {checkpoint.WEIGHTS_FILE: blob, checkpoint.CONFIG_FILE: config_bytes}
    for entry in announce.files:
        entry.size, entry.sha256 = len(files[entry.name]), hashlib.sha256(files[entry.name]).hexdigest()
    return files


def other_frame_size(announce, data):
    config = json.loads(announce.config_json)
    config["render"].update(width=64, height=64)
    announce.config_json = json.dumps(config)
    return data


@pytest.mark.parametrize(
    "damage, reason",
    [(corrupted, "sha256"), (garbage_weights, "not a valid safetensors"), (other_frame_size, "takes 64px frames")],
)
def test_a_bad_publication_is_rejected_with_a_reason_and_serving_goes_on(
    sessions, serve, kit, two_checkpoints, caplog, damage, reason
):
    caplog.set_level(logging.INFO, logger="vlc.server")
    old, new = two_checkpoints
    serve(loaded(old), follow_models=True)
    actor = kit.Actor(sessions[1])
    publisher = checkpoint_bus.CheckpointPublisher(sessions[1], kit.NS)
    announce = checkpoint_bus.describe(new)
    data = {name: (new / name).read_bytes() for name in checkpoint_bus.FILES}
    data = damage(announce, data)
    publisher.announce_raw(announce, data)
    rejection = wait_for_rejection(caplog)
    assert reason in rejection
    assert_still_serving(actor, kit, old)
    publisher.close()


def test_a_checkpoint_trained_on_another_tower_is_refused_and_serving_goes_on(sessions, serve, kit, tmp_path, caplog):
    caplog.set_level(logging.INFO, logger="vlc.server")
    tower = ModelConfig(image_encoder="efficientnet-lite0", text_encoder="hashed", text_dim=16,
                        width=32, heads=2)  # fmt: skip
    old, new = saved(tmp_path, 0, "old", tower), saved(tmp_path, 1, "new", tower)
    serve(loaded(old), follow_models=True)
    announce = checkpoint_bus.describe(new)
    data = {name: (new / name).read_bytes() for name in checkpoint_bus.FILES}
    config = json.loads(data[checkpoint.CONFIG_FILE])
    config["tower"]["sha256"] = "0" * 64  # a head trained on the features of other weights
    data[checkpoint.CONFIG_FILE] = json.dumps(config).encode()
    announce.config_json = data[checkpoint.CONFIG_FILE].decode()
    for entry in announce.files:
        entry.size, entry.sha256 = len(data[entry.name]), hashlib.sha256(data[entry.name]).hexdigest()
    publisher = checkpoint_bus.CheckpointPublisher(sessions[1], kit.NS)
    publisher.announce_raw(announce, data)
    rejection = wait_for_rejection(caplog)
    assert "trained on the tower efficientnet-lite0 sha256 000000000000" in rejection
    actor = kit.Actor(sessions[1])
    assert_still_serving(actor, kit, old)
    publisher.close()


def test_a_late_joining_server_gets_the_latest_announced_model(sessions, kit, two_checkpoints):
    old, new = two_checkpoints
    publisher = checkpoint_bus.CheckpointPublisher(sessions[1], kit.NS)
    announce = publisher.publish(new)
    time.sleep(0.2)
    server = CriticServer(sessions[0], loaded(old), namespace=kit.NS, server_id="late", follow_models=True).start()
    try:
        kit.wait_for_server(sessions[1], "late")  # its queryables reach the other session no sooner
        wait_for_version(sessions[1], kit.NS, announce.version)
    finally:
        server.close()
        publisher.close()


def test_fetch_refuses_an_announcement_with_foreign_file_names(sessions, kit, two_checkpoints, tmp_path):
    announce = checkpoint_bus.describe(two_checkpoints[1])
    announce.files[0].name = "../../etc/passwd"
    with pytest.raises(checkpoint_bus.FetchError, match="a checkpoint is exactly"):
        checkpoint_bus.fetch(sessions[0], kit.NS, announce, tmp_path / "into")
    assert not (tmp_path / "into").exists()
