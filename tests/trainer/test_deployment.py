"""The deployed loop, every part a real process on loopback: vlc-router, a vlc-server behind
it, an actor, and vlc-train --publish handing the server a new model over the bus."""

import subprocess
import sys
import time

import pytest

from vlc_client import server_process
from vlc_client.bus import BusConfig, open_session
from vlc_client.proto import Reward
from vlc_service import checkpoint, checkpoint_bus
from vlc_service.model import ModelConfig
from vlc_trainer.train import Args, main

TASKS = "reach-v3,drawer-open-v3"
TINY = ["--model.image-encoder", "cnn", "--model.text-encoder", "hashed",
        "--model.width", "32", "--model.heads", "2"]  # fmt: skip


def wait_until(condition, what, timeout=20.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


def versions(actor, episode, steps, video):
    for t in steps:
        actor.send(episode, t, video[t])
    answers = actor.answers(len(steps))
    assert all(isinstance(m, Reward) for m in answers), answers
    return {m.model_version for m in answers}


@pytest.mark.slow
def test_router_server_actor_and_trainer_hand_over_a_model(tiny_dataset, tmp_path, endpoint, kit):
    first = main(Args(data=(tiny_dataset,), out=tmp_path / "first", tasks=TASKS, steps=2, captions_per_batch=2,
                      failures_per_batch=2, eval_every=2, val_fraction=0.3, model=ModelConfig.tiny(),
                      progress=False))  # fmt: skip
    old = checkpoint.read_config(first["best"]).version
    logs = tmp_path / "server.log"
    processes, session, actor = [], None, None
    try:  # from the first process on: whatever fails, nothing is left running
        router = subprocess.Popen([sys.executable, "-m", "vlc_service.router", "--listen", endpoint],
                                  stdout=subprocess.PIPE, text=True)  # fmt: skip
        processes.append(router)
        assert "vlc-router: routing on" in router.stdout.readline()  # clients cannot join before it is up
        server = server_process.start_server(
            ["--checkpoint", str(first["best"]), "--mode", "client", "--connect", endpoint, "--namespace", kit.NS,
             "--server-id", "e2e"], stderr=logs.open("w"),
        )  # fmt: skip
        processes.insert(0, server)
        session = open_session(BusConfig(mode="client", connect=(endpoint,)))
        server_process.wait_for_server(session, kit.NS, server, server_id="e2e", timeout=120)
        actor = kit.Actor(session, "actor-e2e")
        video = kit.frames(8)
        assert versions(actor, "running", range(3), video) == {old}

        trainer = subprocess.run(
            [sys.executable, "-m", "vlc_trainer.train", "--data", str(tiny_dataset), "--out", str(tmp_path / "new"),
             "--tasks", TASKS, "--steps", "2", "--eval-every", "2", "--captions-per-batch", "2",
             "--failures-per-batch", "2", "--val-fraction", "0.3", "--seed", "1", "--no-progress", *TINY,
             "--publish", "--namespace", kit.NS, "--mode", "client", "--connect", endpoint,
             "--publish-hold-s", "5"], capture_output=True, text=True, timeout=300,
        )  # fmt: skip
        assert trainer.returncode == 0, trainer.stderr
        new = checkpoint.read_config(tmp_path / "new" / "best").version
        assert new != old and f"published {new}" in trainer.stdout + trainer.stderr
        wait_until(
            lambda: server_process.query_status(session, kit.NS).model_version == new, f"the server to switch to {new}"
        )

        assert versions(actor, "running", range(3, 5), video) == {old}  # in flight: keeps its model
        assert versions(actor, "fresh", range(3), video) == {new}  # new episodes: the new model

        # A corrupted publication: announced as a new version, bytes that do not match it.
        publisher = checkpoint_bus.CheckpointPublisher(session, kit.NS)
        announce = checkpoint_bus.describe(tmp_path / "first" / "best")
        announce.version = "vlc-0123456789ab"
        data = {name: (tmp_path / "first" / "best" / name).read_bytes() for name in checkpoint_bus.FILES}
        data[checkpoint.WEIGHTS_FILE] = data[checkpoint.WEIGHTS_FILE][:-1] + b"\x00"
        publisher.announce_raw(announce, data)
        wait_until(lambda: "rejected checkpoint vlc-0123456789ab" in logs.read_text(), "the rejection in the log")
        assert versions(actor, "after", range(3), video) == {new}  # still serving, on the good model
        publisher.close()
    finally:
        if actor is not None:
            actor.close()
        if session is not None:
            session.close()
        for process in processes:  # the server first, then the router
            process.terminate()
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                process.kill()
    assert [p.returncode for p in processes] == [0, 0]
