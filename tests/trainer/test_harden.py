"""vlc-harden on the tiny tower critic: real searches against a real vlc-server subprocess, real
Meta-World and rendering, the closed loop's trainer and gate, resumed from its own files."""

import json

import pytest

from vlc_service import checkpoint
from vlc_service.checkpoint_files import default_checkpoint
from vlc_trainer.harden import main
from vlc_trainer.harden_cli import Args
from vlc_trainer.loop.archive import EpisodeArchive
from vlc_trainer.loop.ring import OnPolicyEpisode
from vlc_trainer.loop_cli import RoundSettings

TINY = dict(
    tasks="reach-v3,drawer-open-v3", mine_tasks=("reach-v3",), segments=2, hold=6, population=4, generations=1,
    frame_every=3, workers=0, keep_plans=2, progress=False,
    round=RoundSettings(steps_per_round=2, captions_per_batch=2, failures_per_batch=2, on_policy_failures=2,
                        val_fraction=0.3, gate_margin=1.0),
)  # fmt: skip


@pytest.mark.slow  # three rounds, each a server started and a search: about 80 s here
def test_rounds_mine_train_gate_publish_and_a_rerun_resumes_after_the_last(tiny_tower, tmp_path):
    data, start = tiny_tower
    out = tmp_path / "harden"
    summary = main(Args(checkpoint=start, data=(data,), out=out, rounds=1, **TINY))
    entries = [json.loads(line) for line in (out / "rounds.jsonl").read_text().splitlines()]
    assert [e["round"] for e in entries] == [0, 1] and summary["rounds"] == 1
    first = entries[1]
    mined = first["mined_negatives"] + first["mined_positives"] + first["mined_experts"]
    assert first["mined_total"] == mined and first["mined_experts"] <= 1 and first["pairs"] == 1
    pairs = [json.loads(line) for line in (out / "pairs.jsonl").read_text().splitlines()]
    assert [(p["round"], p["scene"]["mt1_seed"], p["scene"]["index"]) for p in pairs] == [(1, 20_000 * 100_000, 0)]
    critic, config = checkpoint.load(start)
    archive = EpisodeArchive(out / "mined", config.render, next(iter(_specs(out))), 512, name="mined", resume=True)
    episodes = archive.load()
    assert len(episodes) == mined and all(isinstance(e, OnPolicyEpisode) for e in episodes)
    assert all(e.episode.frozen.shape[0] == len(e.episode.scores) == 5 for e in episodes)  # 12 steps, every 3rd
    assert {e.record.policy for e in episodes} <= {"mined-negative", "mined-positive", "mined-expert"}
    if first["gate_passed"]:  # gate_margin 1: any R@1 passes, so a round that mined something is kept
        assert (out / first["published"] / "model.safetensors").is_file() and first["version"].startswith("vlc-")
        checkpoint.load(out / first["published"])
    assert first["gate_passed"] == (mined > 0)

    again = main(Args(checkpoint=start, data=(data,), out=out, rounds=2, **TINY))  # resumes: only round 2 runs
    entries = [json.loads(line) for line in (out / "rounds.jsonl").read_text().splitlines()]
    assert [e["round"] for e in entries] == [0, 1, 2] and again["rounds"] == 2
    pairs = [json.loads(line) for line in (out / "pairs.jsonl").read_text().splitlines()]
    assert [p["scene"]["index"] for p in pairs] == [0, 1]  # each round mines a fresh scene
    if first["gate_passed"]:
        assert pairs[1]["model_version"] == first["version"]  # round 2 searched against round 1's critic
    assert main(Args(checkpoint=start, data=(data,), out=out, rounds=2, **TINY))["rounds"] == 2  # nothing left
    assert (out / "rounds.png").stat().st_size > 1000  # the rounds' curve


def _specs(out):
    meta = json.loads((out / "mined" / "dataset.json").read_text())
    yield meta["feature_spec"]


def test_mining_never_touches_the_evaluation_scenes_or_a_task_the_critic_never_trained_on():
    held_out = default_checkpoint().with_name("vlc-mw40")  # only its config.json is read: MW10 was held out of it
    with pytest.raises(ValueError, match="evaluation scenes"):
        Args(checkpoint=held_out, data=(), scene_seed=10_000)
    with pytest.raises(ValueError, match="never trained on"):
        Args(checkpoint=held_out, data=(), mine_tasks=("door-close-v3", "door-open-v3"))
    with pytest.raises(ValueError, match="critic"):
        Args(checkpoint=held_out, data=(), mine_tasks=("door-close-v3",), objectives=("dense",))
    assert Args(checkpoint=held_out, data=(), mine_tasks=("door-close-v3",)).rounds == 3
