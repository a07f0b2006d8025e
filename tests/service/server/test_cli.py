"""vlc-server as a command: a real subprocess on loopback, clean stop on SIGTERM, clear errors."""

import os
import pathlib
import signal
import subprocess
import sys
import threading
import time

import torch
from rerun.chunk import RrdReader

from vlc_client.bus import BusConfig, open_session
from vlc_client.proto import Reward
from vlc_service import checkpoint
from vlc_service.model import Critic, ModelConfig
from vlc_service.server.cli import Args, main

SERVER = [sys.executable, "-m", "vlc_service.server.cli"]


def tiny_checkpoint(tmp_path) -> pathlib.Path:
    torch.manual_seed(0)
    path = tmp_path / "tiny"
    checkpoint.save(path, Critic(ModelConfig.tiny()))
    return path


def test_help_explains_the_flags():
    out = subprocess.run(SERVER + ["--help"], capture_output=True, text=True, check=True).stdout
    for flag in ("--checkpoint", "--device", "--namespace", "--mode", "--listen", "--connect", "--zenoh-config",
                 "--max-batch", "--batch-delay-ms", "--max-episodes", "--max-payload-bytes", "--rerun"):  # fmt: skip
        assert flag in out, flag
    assert "models/vlc-mw50" in out


def test_a_missing_checkpoint_is_a_clear_error(tmp_path, endpoint):
    result = subprocess.run(
        SERVER + ["--checkpoint", str(tmp_path / "nope"), "--listen", endpoint], capture_output=True, text=True
    )
    assert result.returncode == 2
    assert "vlc-server: error:" in result.stderr and "nope is not a checkpoint" in result.stderr


def test_a_taken_port_is_a_clear_error(tmp_path, endpoint):
    blocker = open_session(BusConfig(listen=(endpoint,)))
    try:
        result = subprocess.run(
            SERVER + ["--checkpoint", str(tiny_checkpoint(tmp_path)), "--listen", endpoint],
            capture_output=True,
            text=True,
            timeout=60,
        )
    finally:
        blocker.close()
    assert result.returncode == 2 and f"cannot open a Zenoh peer session on {endpoint}" in result.stderr


def test_the_server_process_answers_an_actor_and_stops_cleanly_on_sigterm(tmp_path, endpoint, kit):
    server = subprocess.Popen(
        SERVER
        + [
            "--checkpoint",
            str(tiny_checkpoint(tmp_path)),
            "--listen",
            endpoint,
            "--namespace",
            kit.NS,
            "--server-id",
            "proc",
            "--follow-models",
        ],  # fmt: skip
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    session = open_session(BusConfig(connect=(endpoint,)))
    try:
        kit.wait_for_server(session, "proc", timeout=60)
        actor = kit.Actor(session)
        for t, frame in enumerate(kit.frames(6)):
            actor.send("e", t, frame, last=t == 5)
        answers = actor.answers(6)
        assert all(isinstance(m, Reward) for m in answers) and [m.step for m in answers] == list(range(6))
        server.send_signal(signal.SIGTERM)
        out, err = server.communicate(timeout=20)
    finally:
        server.kill()
        session.close()
    assert server.returncode == 0, err
    assert "vlc-server: serving vlc-" in out and "6 observations, 6 rewards, 0 errors" in out


def test_main_with_tiny_settings_logs_rewards_to_a_rerun_file(tmp_path, endpoint, kit):
    rrd = tmp_path / "rewards.rrd"
    args = Args(
        checkpoint=tiny_checkpoint(tmp_path),
        namespace=kit.NS,
        server_id="inproc",
        bus=BusConfig(listen=(endpoint,)),
        follow_models=False,
        rerun=f"save:{rrd}",
        duration_s=6.0,
    )
    got = []

    def actor():
        session = open_session(BusConfig(connect=(endpoint,)))
        try:
            kit.wait_for_server(session, "inproc", timeout=5)
            a = kit.Actor(session, "arm-1")
            for t, frame in enumerate(kit.frames(5)):
                a.send("ep-7", t, frame)
            got.extend(a.answers(5))
        finally:
            session.close()

    thread = threading.Thread(target=actor)
    thread.start()
    started = time.monotonic()
    main(args)
    thread.join()
    assert time.monotonic() - started < 30
    assert [m.step for m in got] == list(range(5))
    rows = {}
    for chunk in RrdReader(rrd).stream():
        rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
    assert rows[f"/vlc/{kit.NS}/reward/arm-1/ep-7"] == 5  # one point per step, at the bus key's path
