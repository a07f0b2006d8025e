"""make demo's script, shortened: the whole product runs, reports, and leaves no process behind."""

import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

DEMO = [sys.executable, str(pathlib.Path(__file__).parents[2] / "scripts" / "demo.py")]


def children_of(pid: int) -> list[int]:
    found = []
    for proc in pathlib.Path("/proc").iterdir():
        if proc.name.isdigit():
            try:
                fields = (proc / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.append(int(proc.name))
    return found


def interruptible():
    """Ctrl-C reaches the child even when the tests run from a background shell job, whose
    children inherit SIGINT ignored (POSIX), and Python then never raises KeyboardInterrupt."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.slow
def test_the_demo_runs_server_and_two_actors_and_reports(tmp_path):
    run = subprocess.run(DEMO + ["--steps", "60", "--out", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "0 errors" in run.stdout and "reach-v3: exit 0" in run.stdout
    assert "button-press-topdown-v3: exit 0" in run.stdout
    assert (tmp_path / "demo.rrd").stat().st_size > 0 and "rerun" in run.stdout
    assert (tmp_path / "demo-reach-v3.rrd").stat().st_size > 0


@pytest.mark.slow
@pytest.mark.parametrize("stop", ["ctrl-c", "sigterm"])
def test_ctrl_c_or_sigterm_stops_every_process_of_the_demo_and_the_policies_are_saved(tmp_path, stop):
    demo = subprocess.Popen(
        DEMO + ["--steps", "100000", "--out", str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
        preexec_fn=interruptible,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while len(children_of(demo.pid)) < 3:  # the server and both actors
        assert time.monotonic() < deadline and demo.poll() is None
        time.sleep(0.5)
    kids = children_of(demo.pid)
    metrics = [tmp_path / f"demo-{task}" / "metrics.jsonl" for task in ("reach-v3", "button-press-topdown-v3")]
    while not all(m.exists() and "return" in m.read_text() for m in metrics):  # both actors are learning
        assert time.monotonic() < deadline + 60 and demo.poll() is None
        time.sleep(0.5)
    if stop == "ctrl-c":
        os.killpg(demo.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: every process gets it
    else:
        demo.send_signal(signal.SIGTERM)  # kill, a supervisor: the demo alone gets it and stops the rest
    out, _ = demo.communicate(timeout=60)
    assert demo.returncode == 130 and "interrupted" in out, out[-3000:]
    assert not [k for k in kids if pathlib.Path(f"/proc/{k}").exists()]
    assert (tmp_path / "demo-reach-v3" / "policy.json").exists()
    assert (tmp_path / "demo-button-press-topdown-v3" / "policy.json").exists()


def test_the_demo_starts_actors_and_its_server_with_what_their_own_options_parse(tmp_path, monkeypatch):
    import importlib.util

    import tyro

    from vlc_client.actor.options import Args as ActorArgs
    from vlc_service.checkpoint_files import default_checkpoint
    from vlc_service.server.cli import Args as ServerArgs

    spec = importlib.util.spec_from_file_location("demo", DEMO[1])
    demo = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "demo", demo)  # its dataclasses look their module up while being built
    spec.loader.exec_module(demo)
    argv = demo.actor_command(demo.Args(steps=90, out=tmp_path), 1, "reach-v3", "tcp/127.0.0.1:7001", "demo-ns")
    assert argv[0] == demo.BIN / "vlc-actor"
    actor = tyro.cli(ActorArgs, args=[str(a) for a in argv[1:]])
    assert actor.reward == "vlc" and actor.bus.connect == ("tcp/127.0.0.1:7001",) and actor.namespace == "demo-ns"
    assert (actor.total_steps, actor.learning_starts, actor.eval_every) == (90, 30, 45)
    assert (
        actor.sac.batch_size == 128 and actor.actor_id == "demo-1-reach-v3" and actor.out == tmp_path / "demo-reach-v3"
    )
    server = tyro.cli(ServerArgs, args=demo.server_flags("tcp/127.0.0.1:7001", "demo-ns", tmp_path / "demo.rrd"))
    assert server.server_id == "demo" and server.bus.listen == ("tcp/127.0.0.1:7001",) and server.namespace == "demo-ns"
    assert server.rerun == f"save:{tmp_path / 'demo.rrd'}" and server.checkpoint == default_checkpoint()
