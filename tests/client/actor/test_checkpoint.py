"""A stopped vlc-actor run resumed from its checkpoint ends where an unstopped run ends."""

import json

import pytest
import torch
from safetensors.torch import load_file

from vlc_client.actor import checkpoint
from vlc_client.actor.cli import Args, main
from vlc_client.actor.training import TrainingLoop


def tiny(out, **changes):
    # 4 episodes of 100 steps; updates from step 150; a checkpoint after episodes 2 and 3.
    settings = dict(task="reach-v3", reward="dense", total_steps=400, learning_starts=150, max_episode_steps=100,
                    eval_every=200, eval_episodes=1, checkpoint_every=150, out=out,
                    sac={"hidden": (16, 16), "batch_size": 16})  # fmt: skip
    settings.update(changes)
    from vlc_client.actor.sac_config import SACConfig

    return Args(**{**settings, "sac": SACConfig(**settings["sac"])})


def metrics(run):
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


def stop_after_first_checkpoint(monkeypatch):
    save = TrainingLoop.save_checkpoint

    def save_then_stop(self, step):
        save(self, step)
        raise KeyboardInterrupt  # as a supervisor's SIGTERM would, just after the checkpoint

    monkeypatch.setattr(TrainingLoop, "save_checkpoint", save_then_stop)


@pytest.mark.slow
def test_a_resumed_run_ends_with_the_weights_and_metrics_of_an_unstopped_one(tmp_path, monkeypatch):
    whole = main(tiny(tmp_path / "whole"))
    assert not (tmp_path / "whole" / checkpoint.FILE).exists()  # removed when the run ended

    with monkeypatch.context() as patch:
        stop_after_first_checkpoint(patch)
        with pytest.raises(KeyboardInterrupt):
            main(tiny(tmp_path / "stopped"))
    saved = checkpoint.Checkpoint.read(tmp_path / "stopped")
    assert saved.step == 200 and saved.state["buffer"]["n"] == 200
    assert [m["step"] for m in metrics(tmp_path / "stopped")] == [100, 200, 200]

    resumed = main(tiny(tmp_path / "stopped", resume=True))
    assert resumed["resumed_at"] == [200] and resumed["steps"] == whole["steps"] == 400
    assert resumed["evals"] == whole["evals"] and resumed["episodes"] == whole["episodes"] == 4
    assert metrics(tmp_path / "stopped") == metrics(tmp_path / "whole")
    a, b = (
        load_file(str(tmp_path / "whole" / "policy.safetensors")),
        load_file(str(tmp_path / "stopped" / "policy.safetensors")),
    )
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert not (tmp_path / "stopped" / checkpoint.FILE).exists()


def test_resume_refuses_a_checkpoint_of_other_settings_and_starts_afresh_without_one(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    args = tiny(run, resume=True)
    checkpoint.Checkpoint(200, checkpoint.settings_of(tiny(run, seed=3)), {}, {"x": torch.zeros(1)}).write(run)
    from vlc_client.actor.cli import resumable

    with pytest.raises(ValueError, match=r"other settings \(seed: 3 then, 0 now\)"):
        resumable(args)
    assert (run / checkpoint.FILE).exists()  # nothing lost
    checkpoint.remove(run)
    assert resumable(args) is None and "no checkpoint" in capsys.readouterr().out


def test_a_setting_added_since_the_checkpoint_counts_as_its_default(tmp_path):
    from vlc_client.actor.cli import resumable

    run = tmp_path / "run"
    run.mkdir()
    older = checkpoint.settings_of(tiny(run))
    del older["vlc_after_success"]  # a checkpoint written before vlc-actor had the option
    checkpoint.Checkpoint(200, older, {}, {"x": torch.zeros(1)}).write(run)
    assert resumable(tiny(run, resume=True)).step == 200  # the option at its default: the same run
    with pytest.raises(ValueError, match=r"other settings \(vlc_after_success: 'score' then, 'hold' now\)"):
        resumable(tiny(run, resume=True, vlc_after_success="hold"))


def test_metrics_after_the_checkpoint_are_dropped(tmp_path):
    path = tmp_path / "metrics.jsonl"
    path.write_text("".join(json.dumps({"step": s}) + "\n" for s in (100, 200, 300)))
    assert checkpoint.truncate_metrics(path, 200) == 1
    assert [json.loads(x)["step"] for x in path.read_text().splitlines()] == [100, 200]
