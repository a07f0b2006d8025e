"""scripts/device-serve.sh, the GPU machine's serving and training figures: its CPU dry run end
to end, and its clear refusals. The GPU run itself needs a lent device (mocked nowhere: it is not
run here)."""

import functools
import json
import os
import pathlib
import shutil
import sys
import zipfile

import pytest


@pytest.fixture
def device_serve(bash_script):
    return functools.partial(bash_script, "device-serve.sh")


def test_a_missing_mode_or_missing_wheels_is_refused_clearly(device_serve, tmp_path):
    usage = device_serve()
    assert usage.returncode == 2 and "usage: bash scripts/device-serve.sh run|dry-run" in usage.stderr
    no_wheels = device_serve("run", WHEELS=str(tmp_path / "none"), OUT=str(tmp_path / "out"))
    assert no_wheels.returncode == 2 and "no wheels in" in no_wheels.stderr and "make device-wheels" in no_wheels.stderr


@pytest.mark.slow
def test_the_dry_run_measures_serving_and_training_with_a_real_server_and_returns_its_files(device_serve, tmp_path):
    out = tmp_path / "out"
    done = device_serve("dry-run", OUT=str(out), VARIANTS="trace:fp32 eager:fp32", ACTORS="1 2", STEPS="30")
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert sorted(p.name for p in out.iterdir()) == [
        "bench.log", "env.txt", "serve-eager-fp32.json", "serve-trace-fp32.json", "train.json"]  # fmt: skip
    for variant in ("trace", "eager"):
        serve = json.loads((out / f"serve-{variant}-fp32.json").read_text())
        assert serve["device"] == "cpu" and serve["graph"] == variant and serve["actor_processes"] == 2
        assert [row["actors"] for row in serve["rows"]] == [1, 2]
        assert all(row["bus_steps_per_s"] > 0 and row["reencode_steps_per_s"] > 0 for row in serve["rows"])
    train = json.loads((out / "train.json").read_text())
    assert train["device"] == "cpu" and train["text_encoder"] == "hashed" and train["rows"][0]["clips_per_s"] > 0
    log = (out / "bench.log").read_text()
    assert "serve trace:fp32: exit 0" in log and "serve eager:fp32: exit 0" in log and "train: exit 0" in log
    assert "DEVICE=cpu" in (out / "env.txt").read_text()


@pytest.mark.slow
def test_a_spent_budget_skips_what_is_left_and_says_so(device_serve, tmp_path):
    out = tmp_path / "out"
    done = device_serve("dry-run", OUT=str(out), BUDGET_S="20")
    assert done.returncode == 0, done.stderr[-2000:]
    log = (out / "bench.log").read_text()
    assert "train skipped" in log and "serve trace:fp32 skipped" in log


def probe_wheel(folder: pathlib.Path) -> None:
    """A one-module wheel, standing in for the wheels the device call carries."""
    folder.mkdir(parents=True)
    with zipfile.ZipFile(folder / "vlc_probe-0.1-py3-none-any.whl", "w") as wheel:
        wheel.writestr("vlc_probe/__init__.py", "")
        wheel.writestr("vlc_probe-0.1.dist-info/METADATA", "Metadata-Version: 2.1\nName: vlc-probe\nVersion: 0.1\n")
        wheel.writestr("vlc_probe-0.1.dist-info/WHEEL",
                       "Wheel-Version: 1.0\nGenerator: test\nRoot-Is-Purelib: true\nTag: py3-none-any\n")  # fmt: skip
        wheel.writestr("vlc_probe-0.1.dist-info/RECORD", "")


def bare_interpreter(root: pathlib.Path) -> pathlib.Path:
    """This venv's interpreter and packages without its console scripts, as python3 on a PATH: like
    the GPU image, where our code is on PYTHONPATH and no vlc-server is installed."""
    venv = pathlib.Path(sys.prefix)
    (root / "bin").mkdir(parents=True)
    shutil.copy(venv / "pyvenv.cfg", root / "pyvenv.cfg")
    (root / "lib").symlink_to(venv / "lib")
    (root / "bin" / "python3").symlink_to(pathlib.Path(sys.executable).resolve())
    return root / "bin"


@pytest.mark.slow
def test_the_run_mode_installs_the_carried_wheels_and_serves_with_no_installed_server_script(device_serve, tmp_path):
    wheels, site, out = tmp_path / "whl", tmp_path / "site", tmp_path / "out"
    probe_wheel(wheels)
    bin_ = bare_interpreter(tmp_path / "image")
    done = device_serve("run", WHEELS=str(wheels), SITE=str(site), OUT=str(out), PATH=f"{bin_}:{os.environ['PATH']}",
                        DEVICE="cpu", VARIANTS="trace:fp32", ACTORS="1", STEPS="20", REPEATS="1", PROCS="1",
                        LONG_STEPS="30", MEMORY_EPISODES="2", MEMORY_STEPS="3",
                        TRAIN_FLAGS="--encoders cnn --steps 1 --repeats 1")  # fmt: skip
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert (site / "vlc_probe" / "__init__.py").is_file()  # the carried wheels went to SITE
    assert not (bin_ / "vlc-server").exists()  # so the server ran as python3 -m vlc_service.server.cli
    serve = json.loads((out / "serve-trace-fp32.json").read_text())
    assert serve["device"] == "cpu" and serve["rows"][0]["bus_steps_per_s"] > 0
    assert "serve trace:fp32: exit 0" in (out / "bench.log").read_text()
