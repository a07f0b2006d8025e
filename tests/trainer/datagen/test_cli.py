"""vlc-datagen end to end on tiny settings: labels, determinism, resume, workers, bad input."""

import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from vlc_trainer.data import Dataset, DatasetError
from vlc_trainer.datagen.cli import main
from vlc_trainer.datagen.worker import MIN_FRAMES

MANIFEST_KEYS = {
    "task",
    "caption",
    "success",
    "policy",
    "seed",
    "length",
    "camera",
    "width",
    "height",
    "frame_stride",
    "file",
}


def arrays(root):
    data = Dataset(root)
    return {r.id: data.load(r) for r in data}


def interruptible():
    """Ctrl-C reaches the child even when the tests run from a background shell job, whose
    children inherit SIGINT ignored (POSIX), and Python then never raises KeyboardInterrupt."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_every_episode_is_labelled_by_its_own_outcome(tiny_dataset):
    data = Dataset(tiny_dataset)
    assert len(data) == 6 and data.tasks == ["drawer-open-v3", "reach-v3"]
    assert {r.policy for r in data} == {"expert", "noisy-0.7", "expert-stopped"}
    for record in data:
        episode = data.load(record, verify=True)
        assert record.success == bool(episode.success[-1])
        assert record.caption == {"reach-v3": "Reach a goal position", "drawer-open-v3": "Open a drawer"}[record.task]
        assert episode.frame_steps[0] == 0 and episode.frame_steps[-1] == record.length
        assert len(episode.frame_steps) >= min(MIN_FRAMES, record.length + 1)
        assert episode.frames.shape[1:] == (32, 32, 3)
    assert all(r.success for r in data.select(policies=["expert"]))
    assert not any(r.success for r in data.select(policies=["expert-stopped"]))
    line = json.loads((tiny_dataset / "manifest.jsonl").read_text().splitlines()[0])
    assert MANIFEST_KEYS <= set(line)
    info = json.loads((tiny_dataset / "dataset.json").read_text())
    assert info["render"]["camera"] == "corner" and info["render"]["rotate_180"] and info["frame_stride"] == 2


@pytest.mark.slow  # a long datagen run (10 s)
def test_noisy_successes_are_kept_as_successes_of_that_policy(tmp_path, tiny_args):
    summary = main(tiny_args(tmp_path / "d", tasks="reach-v3", successes=0, failures=4, stopped=0, max_steps=200))
    noisy = summary["policies"]["noisy-0.7"]
    assert noisy["episodes"] == 4 and 0 < noisy["successes"] < 4  # both outcomes, none dropped
    assert {r.success for r in Dataset(tmp_path / "d")} == {True, False}


@pytest.mark.slow
def test_same_seed_same_episodes_other_seed_other_scenes(tiny_dataset, tmp_path, tiny_args):
    # Two spawned workers must give exactly what one in-process worker gave.
    main(tiny_args(tmp_path / "again", workers=2))
    first, again = arrays(tiny_dataset), arrays(tmp_path / "again")
    assert first.keys() == again.keys()
    for key in first:
        for name in ("frames", "actions", "success"):
            np.testing.assert_array_equal(getattr(first[key], name), getattr(again[key], name), err_msg=key)
    main(tiny_args(tmp_path / "other", seed=1, tasks="reach-v3", failures=0, stopped=0))
    other = arrays(tmp_path / "other")["reach-v3/expert-00000"]
    assert not np.array_equal(other.frames[0], first["reach-v3/expert-00000"].frames[0])


def test_shared_scenes_start_from_the_same_frame(tmp_path, tiny_args):
    main(tiny_args(tmp_path / "d", tasks="reach-v3", successes=1, failures=2, stopped=0, scenes=1))
    data = Dataset(tmp_path / "d")
    firsts = [data.load(r).frames[0] for r in data]
    assert len({(r.scene_mt1_seed, r.scene_index) for r in data}) == 1
    for frame in firsts[1:]:
        np.testing.assert_array_equal(frame, firsts[0])


def test_rerun_skips_finished_and_redoes_missing_or_damaged(dataset_copy, tiny_args):
    before = arrays(dataset_copy)
    assert main(tiny_args(dataset_copy))["written"] == 0

    manifest = dataset_copy / "manifest.jsonl"
    lines = manifest.read_text().splitlines(keepends=True)
    dropped = json.loads(lines[-1])["id"]
    damaged = json.loads(lines[0])
    manifest.write_text("".join(lines[:-1]) + lines[-1][:25])  # a torn last line
    path = dataset_copy / damaged["file"]
    path.write_bytes(path.read_bytes()[:100])

    summary = main(tiny_args(dataset_copy))
    assert summary["written"] == 2 and summary["skipped"] == 4
    assert path.with_name(path.name + ".corrupt").exists()  # set aside, not deleted
    after = arrays(dataset_copy)
    for key in (dropped, damaged["id"]):
        np.testing.assert_array_equal(after[key].frames, before[key].frames)


def test_resuming_with_other_settings_changes_nothing(dataset_copy, tiny_args):
    info = (dataset_copy / "dataset.json").read_text()
    with pytest.raises(DatasetError, match="render"):
        main(tiny_args(dataset_copy, resolution=48))
    with pytest.raises(DatasetError, match="render"):  # frames without MSAA do not join frames with it
        main(tiny_args(dataset_copy, multisample=4))
    with pytest.raises(DatasetError, match="seed: 0 there, 3 now"):
        main(tiny_args(dataset_copy, seed=3))
    assert (dataset_copy / "dataset.json").read_text() == info
    assert len(Dataset(dataset_copy)) == 6


def datagen(*argv, **kwargs):
    exe = pathlib.Path(sys.executable).with_name("vlc-datagen")
    done = subprocess.run([str(exe), *argv], capture_output=True, text=True, timeout=120, **kwargs)
    # tyro draws argument errors in a wrapped box: compare words, not the layout.
    done.stderr = " ".join(done.stderr.replace("│", " ").split())
    return done


def datagen_here(monkeypatch, capsys, *argv):
    """vlc-datagen's own entry point in this process: (exit code, stderr words); the subprocess
    path itself is covered by test_cli_help_and_a_real_run."""
    from vlc_trainer.datagen.cli import cli

    monkeypatch.setattr(sys, "argv", ["vlc-datagen", *argv])
    with pytest.raises(SystemExit) as stopped:
        cli()
    return stopped.value.code, " ".join(capsys.readouterr().err.replace("│", " ").split())


def test_cli_help_and_a_real_run(tmp_path):
    assert "--successes" in datagen("--help").stdout
    done = datagen("--tasks", "reach-v3", "--successes", "1", "--failures", "0", "--resolution", "24",
                   "--out", str(tmp_path / "d"), "--no-progress")  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "wrote 1 episodes" in done.stdout and "expert" in done.stdout


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--tasks", "reach-v2"], "unknown Meta-World v3 task 'reach-v2'; did you mean reach-v3"),
        (["--resolution", "8"], "bad resolution: width=8"),
        (["--camera", "side"], "unknown camera 'side'"),
        (["--multisample", "3"], "bad multisample=3"),
        (["--successes", "-1"], "--successes must be >= 0"),
        (["--noise-prob", "2"], "noise probability must be in [0, 1]"),
    ],
)
def test_cli_bad_arguments_are_named(tmp_path, monkeypatch, capsys, argv, message):
    code, err = datagen_here(monkeypatch, capsys, "--out", str(tmp_path / "d"), *argv)
    assert code == 2 and message in err, err
    assert not (tmp_path / "d").exists()


def test_cli_unusable_output_directories(tmp_path, monkeypatch, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    code, err = datagen_here(monkeypatch, capsys, "--tasks", "reach-v3", "--out", str(blocker / "d"))
    assert code == 2 and "cannot write to output directory" in err
    other = tmp_path / "notes"
    other.mkdir()
    (other / "mine.txt").write_text("keep me")
    code, err = datagen_here(monkeypatch, capsys, "--tasks", "reach-v3", "--out", str(other))
    assert code == 2 and "is not a VLC dataset" in err
    assert os.listdir(other) == ["mine.txt"] and (other / "mine.txt").read_text() == "keep me"


@pytest.mark.slow
def test_ctrl_c_keeps_finished_episodes_and_a_rerun_finishes(tmp_path):
    import signal
    import time

    out = tmp_path / "d"
    exe = pathlib.Path(sys.executable).with_name("vlc-datagen")
    argv = [str(exe), "--tasks", "reach-v3", "--successes", "6", "--failures", "0", "--resolution", "24",
            "--workers", "2", "--out", str(out), "--no-progress"]  # fmt: skip
    # A new session, signalled as a whole: what Ctrl-C in a terminal does to the process group.
    proc = subprocess.Popen(
        argv,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=interruptible,
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (out / "manifest.jsonl").exists():
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "interrupted" in err, err
    kept = len(Dataset(out))
    assert 1 <= kept < 6
    done = datagen("--tasks", "reach-v3", "--successes", "6", "--failures", "0", "--resolution", "24",
                   "--out", str(out), "--no-progress")  # fmt: skip
    assert done.returncode == 0 and f"({kept} already there)" in done.stdout
    assert len(Dataset(out)) == 6 and not list(out.glob("episodes/**/.*.tmp-*"))
