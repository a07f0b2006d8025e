"""scripts/subset_dataset.py: the same episodes as the source, files linked, nothing copied."""

import pathlib
import subprocess
import sys

import numpy as np

from vlc_trainer.data import Dataset
from vlc_trainer.datagen.cli import Args, main

SCRIPT = [sys.executable, str(pathlib.Path(__file__).parents[2] / "scripts" / "subset_dataset.py")]


def test_a_subset_lists_the_first_episodes_of_the_chosen_policies(tmp_path):
    source = tmp_path / "source"
    main(Args(out=source, tasks="reach-v3", successes=2, failures=2, stopped=1, max_steps=40, resolution=32,
              multisample=0, workers=1, progress=False))  # fmt: skip
    out = tmp_path / "subset"
    run = subprocess.run([*SCRIPT, str(source), str(out), "--tasks", "reach-v3", "--per-policy", "1",
                          "--policies", "expert", "noisy-0.7"], capture_output=True, text=True)  # fmt: skip
    assert run.returncode == 0, run.stderr
    subset, full = Dataset(out), Dataset(source)
    assert sorted(r.id for r in subset) == ["reach-v3/expert-00000", "reach-v3/noisy-0.7-00000"]
    for record in subset:
        assert (out / record.file).is_symlink()
        np.testing.assert_array_equal(subset.load(record, verify=True).frames, full.load(full[record.id]).frames)
    again = subprocess.run([*SCRIPT, str(source), str(out), "--per-policy", "1", "--policies", "expert"],
                           capture_output=True, text=True)  # fmt: skip
    assert again.returncode == 2 and "exists" in again.stderr
    missing = subprocess.run([*SCRIPT, str(tmp_path / "nowhere"), str(tmp_path / "x"), "--per-policy", "1",
                              "--policies", "expert"], capture_output=True, text=True)  # fmt: skip
    assert missing.returncode == 2 and "Traceback" not in missing.stderr and not (tmp_path / "x").exists()
