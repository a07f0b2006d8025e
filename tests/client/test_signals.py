"""The first SIGTERM or Ctrl-C stops a process like Ctrl-C; the ones after it cannot cut its clean-up short."""

import os
import signal
import subprocess
import sys
import time

import pytest

from vlc_client.signals import stop_once_on_sigterm_or_ctrl_c, stop_processes


@pytest.fixture
def restored_handlers():
    """Python's own Ctrl-C handler to start from, as in a foreground process (tests started by a
    background job inherit SIGINT ignored), and the test runner's handlers back afterwards."""
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGINT)}
    signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    for sig, handler in saved.items():
        signal.signal(sig, handler)


def test_first_sigterm_raises_keyboard_interrupt_and_later_signals_are_ignored(restored_handlers):
    stop_once_on_sigterm_or_ctrl_c()
    with pytest.raises(KeyboardInterrupt):
        os.kill(os.getpid(), signal.SIGTERM)
    os.kill(os.getpid(), signal.SIGTERM)  # during the clean-up: no second interrupt
    os.kill(os.getpid(), signal.SIGINT)
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN and signal.getsignal(signal.SIGINT) is signal.SIG_IGN


def test_ctrl_c_first_also_stops_once(restored_handlers):
    stop_once_on_sigterm_or_ctrl_c()
    with pytest.raises(KeyboardInterrupt):
        os.kill(os.getpid(), signal.SIGINT)
    os.kill(os.getpid(), signal.SIGTERM)  # the parent's stop that follows a Ctrl-C
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN


def test_an_ignored_sigint_stays_ignored(restored_handlers):
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # how a non-interactive shell starts a background job
    stop_once_on_sigterm_or_ctrl_c()
    os.kill(os.getpid(), signal.SIGINT)
    assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN and callable(signal.getsignal(signal.SIGTERM))


def test_stop_processes_lets_children_save_and_kills_the_ones_that_do_not_stop(tmp_path):
    saves = ("import signal, sys, time, pathlib\n"
             "signal.signal(signal.SIGTERM, lambda *_: (pathlib.Path(sys.argv[1]).write_text('saved'), sys.exit(0)))\n"
             "print('up', flush=True); time.sleep(60)")  # fmt: skip
    stuck = (
        "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); print('up', flush=True); time.sleep(60)"
    )
    children = [subprocess.Popen([sys.executable, "-c", code, str(tmp_path / "saved")], stdout=subprocess.PIPE, text=True)
                for code in (saves, stuck)]  # fmt: skip
    for child in children:
        assert child.stdout.readline() == "up\n"  # handlers are in place
    started = time.monotonic()
    stop_processes(children, timeout=2)
    assert children[0].returncode == 0 and (tmp_path / "saved").read_text() == "saved"
    assert children[1].returncode == -9 and time.monotonic() - started < 10
