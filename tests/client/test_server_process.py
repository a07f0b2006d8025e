"""The vlc-server harness: real processes and real Zenoh sessions on loopback."""

import pathlib
import subprocess
import sys
import time

import pytest

from vlc_client.server_process import (
    ServerNotUp,
    query_status,
    server_command,
    server_executable,
    start_server,
    wait_for_server,
    wait_for_server_at,
)
from vlc_client.signals import stop_processes


def test_the_server_executable_is_the_one_beside_this_interpreter():
    assert server_executable().parent == pathlib.Path(sys.executable).parent
    assert server_executable().exists()  # installed with vlc-service in this venv
    assert server_command() == [str(server_executable())]


def test_without_an_installed_script_the_server_runs_as_a_module_of_the_interpreter(tmp_path):
    bare = str(tmp_path / "python3")  # an image's interpreter with our packages on PYTHONPATH only
    assert server_command(bare) == [bare, "-m", "vlc_service.server.cli"]
    help_ = subprocess.run([sys.executable, "-m", "vlc_service.server.cli", "--help"], capture_output=True, text=True,
                           timeout=60)  # fmt: skip
    assert help_.returncode == 0 and "--checkpoint" in help_.stdout


def test_a_process_that_exits_at_once_fails_the_wait_quickly_quoting_its_stderr(sessions):
    code = "import sys; sys.stderr.write('loading the model\\nboom: bad checkpoint\\n'); sys.exit(3)"
    dying = subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.PIPE, text=True)
    started = time.monotonic()
    with pytest.raises(ServerNotUp, match="exited with status 3") as caught:
        wait_for_server(sessions[1], "test", dying, timeout=60)
    assert time.monotonic() - started < 10  # not the 60 s timeout
    assert "boom: bad checkpoint" in str(caught.value) and "loading the model" in str(caught.value)


def test_a_dead_process_whose_stderr_is_not_piped_is_still_named(sessions):
    dying = subprocess.Popen([sys.executable, "-c", "raise SystemExit(4)"], stderr=subprocess.DEVNULL)
    with pytest.raises(ServerNotUp, match="exited with status 4 before it came up$"):
        wait_for_server(sessions[1], "test", dying, timeout=60)


def test_waiting_at_an_endpoint_needs_no_session_of_the_callers(endpoint):
    dying = subprocess.Popen([sys.executable, "-c", "raise SystemExit(5)"], stderr=subprocess.PIPE, text=True)
    with pytest.raises(ServerNotUp, match="exited with status 5"):
        wait_for_server_at(endpoint, "test", dying, timeout=60)
    with pytest.raises(ServerNotUp, match="within 0.2 s"):
        wait_for_server_at(endpoint, "test", timeout=0.2)


def test_a_real_vlc_server_with_a_bad_flag_fails_the_wait_with_its_usage_error(sessions):
    server = start_server(["--no-such-flag"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    with pytest.raises(ServerNotUp, match="no-such-flag"):
        wait_for_server(sessions[1], "test", server, timeout=120)


def test_no_server_times_out_naming_the_key_it_waited_on(sessions):
    started = time.monotonic()
    with pytest.raises(ServerNotUp, match="within 0.3 s: no liveliness token on vlc/test/alive/server/ghost"):
        wait_for_server(sessions[1], "test", server_id="ghost", timeout=0.3)
    assert time.monotonic() - started < 5


def test_query_status_is_none_when_nobody_answers(sessions):
    assert query_status(sessions[1], "test", timeout=0.5) is None


def test_wait_and_status_against_an_in_process_server(sessions, serve, kit):
    serve(server_id="s-status")
    wait_for_server(sessions[1], kit.NS, timeout=5)  # any server of the namespace
    wait_for_server(sessions[1], kit.NS, server_id="s-status", timeout=5)
    status = query_status(sessions[1], kit.NS)
    assert status is not None and status.model_version == kit.tiny_model().version


@pytest.mark.slow
def test_a_real_vlc_server_comes_up_and_reports_its_status(tmp_path, endpoint):
    import torch

    from vlc_client.bus import BusConfig, open_session
    from vlc_service import checkpoint
    from vlc_service.model import Critic, ModelConfig

    torch.manual_seed(0)
    checkpoint.save(tmp_path / "tiny", Critic(ModelConfig.tiny()), extra={"render": {"width": 32, "height": 32}})
    server = start_server(
        ["--checkpoint", str(tmp_path / "tiny"), "--listen", endpoint, "--namespace", "test", "--server-id", "real",
         "--no-follow-models", "--log-level", "warning"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip
    wait_for_server_at(endpoint, "test", server, server_id="real", timeout=120)
    session = open_session(BusConfig(connect=(endpoint,)))
    try:
        wait_for_server(session, "test", server, timeout=10)  # up, so at once
        status = query_status(session, "test")
        assert status is not None and status.server_id == "real" and status.model_version
    finally:
        session.close()
        stop_processes([server], timeout=20)
    assert server.poll() is not None
