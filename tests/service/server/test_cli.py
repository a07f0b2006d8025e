"""vlc-server as a command: a real subprocess on loopback, clean stop on SIGTERM, clear errors."""

import os
import pathlib
import signal
import subprocess
import sys
import threading
import time

import pytest
import torch
from rerun.chunk import RrdReader

from vlc_client.bus import BusConfig, open_session
from vlc_client.proto import Reward
from vlc_service import checkpoint
from vlc_service.live_view import RerunLimits
from vlc_service.model import Critic, ModelConfig
from vlc_service.server.cli import Args, main

SERVER = [sys.executable, "-m", "vlc_service.server.cli"]


def tiny_checkpoint(tmp_path) -> pathlib.Path:
    torch.manual_seed(0)
    path = tmp_path / "tiny"
    checkpoint.save(path, Critic(ModelConfig.tiny()), extra={"render": {"width": 32, "height": 32}})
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


@pytest.mark.slow  # a vlc-server/vlc-record process: 6-8 s, kept out of the 5-minute quick tier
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


def rrd_contents(path):
    """({entity: {column: [values of its static or temporal rows]}}, [(view class, name, origin)])."""
    reader = RrdReader(path)
    data = {}
    for chunk in reader.stream():
        batch = chunk.to_record_batch()
        columns = data.setdefault(str(chunk.entity_path), {})
        for name in batch.schema.names:
            if ":" in name:  # Archetype:component
                columns.setdefault(name, []).extend(batch.column(name).to_pylist())
    views = []
    for store in reader.blueprints():
        for chunk in reader.stream(store=store):
            batch = chunk.to_record_batch()
            if "ViewBlueprint:class_identifier" in batch.schema.names:
                row = {n: batch.column(n).to_pylist()[0] for n in batch.schema.names if n.startswith("ViewBlueprint:")}
                views.append((row["ViewBlueprint:class_identifier"][0], row.get("ViewBlueprint:display_name", [""])[0],
                              row.get("ViewBlueprint:space_origin", [""])[0]))  # fmt: skip
    return data, views


@pytest.mark.slow  # a vlc-server/vlc-record process: 6-8 s, kept out of the 5-minute quick tier
def test_main_with_tiny_settings_logs_the_live_view_to_a_rerun_file(tmp_path, endpoint, kit):
    rrd = tmp_path / "rewards.rrd"
    args = Args(
        checkpoint=tiny_checkpoint(tmp_path),
        namespace=kit.NS,
        server_id="inproc",
        bus=BusConfig(listen=(endpoint,)),
        follow_models=False,
        rerun=f"save:{rrd}",
        rerun_view=RerunLimits(reward_every=1, frame_every=10, keep_episodes=1),
        duration_s=6.0,
    )
    got = []

    def actor():
        session = open_session(BusConfig(connect=(endpoint,)))
        try:
            kit.wait_for_server(session, "inproc", timeout=5)
            a = kit.Actor(session, "arm-1")
            for t, frame in enumerate(kit.frames(5)):
                obs = a.observation("ep-7", t, frame, last=t == 4)
                obs.success = t == 4
                a.send_raw(obs.SerializeToString())
            for t, frame in enumerate(kit.frames(3)):
                a.send("ep-8", t, frame)
            got.extend(a.answers(8))
        finally:
            session.close()

    thread = threading.Thread(target=actor)
    thread.start()
    started = time.monotonic()
    main(args)
    thread.join()
    assert time.monotonic() - started < 30
    assert [m.step for m in got] == [0, 1, 2, 3, 4, 0, 1, 2]
    data, views = rrd_contents(rrd)
    done, playing = data[f"/vlc/{kit.NS}/reward/arm-1/ep-7"], data[f"/vlc/{kit.NS}/reward/arm-1/ep-8"]
    assert len(done["Scalars:scalars"]) == 5 and len(playing["Scalars:scalars"]) == 3  # a point per step
    assert done["SeriesLines:names"][-1] == ["ep-7 (success)"]  # styled by the flag of its last step
    assert done["SeriesLines:visible_series"][-1] == [False]  # beyond keep_episodes=1: hidden
    assert playing["SeriesLines:names"][-1] == ["ep-8 (latest)"]
    assert len(data[f"/vlc/{kit.NS}/camera/arm-1"]["Image:buffer"]) == 3  # steps 0 and 4 of ep-7, 0 of ep-8
    (table,) = set(map(str, data[f"/vlc/{kit.NS}/server/inproc/health"]["TextDocument:text"][-1:]))
    assert "latency p50 ms" in table and "vlc-" in table
    assert ("TimeSeries", "arm-1: reward per step, one line per episode", f"vlc/{kit.NS}/reward/arm-1") in views
    assert ("2D", f"arm-1: {kit.CAPTION}", f"vlc/{kit.NS}/camera/arm-1") in views
    assert {"TextDocument", "TextLog"} <= {v[0] for v in views}


def test_the_view_decimates_but_keeps_every_episode_s_first_and_last_step():
    from vlc_service.live_view import every_nth

    assert [t for t in range(10) if every_nth(t, last=t == 7, every=3)] == [0, 3, 6, 7, 9]


def test_a_private_servers_flags_parse_back_to_its_settings_nested_ones_included():
    import tyro

    from vlc_service.server.cli import private_server_flags
    from vlc_service.settings import Inference, Limits

    flags = private_server_flags(pathlib.Path("models/vlc-mw40"), "tcp/127.0.0.1:7001", "bench", threads=1,
                                 inference=Inference(graph="eager", bf16=True), limits=Limits(max_episodes=2048))  # fmt: skip
    args = tyro.cli(Args, args=flags)
    assert args.checkpoint == pathlib.Path("models/vlc-mw40") and args.bus.listen == ("tcp/127.0.0.1:7001",)
    assert (args.namespace, args.threads, args.follow_models, args.log_level) == ("bench", 1, False, "warning")
    assert args.inference == Inference(graph="eager", bf16=True) and args.limits.max_episodes == 2048
    assert "--listen" in flags and not any(f.startswith("--bus.") for f in flags)  # tyro's flat names
    follows = tyro.cli(
        Args, args=private_server_flags(pathlib.Path("m"), "tcp/127.0.0.1:7002", "loop", follow_models=True)
    )
    assert follows.follow_models
