"""vlc-harden on the tiny tower critic: real searches against a real vlc-server subprocess, real
Meta-World and rendering, the closed loop's trainer and gate, resumed from its own files."""

import dataclasses
import json

import numpy as np
import pytest

from vlc_client.tasks import caption_of
from vlc_service import checkpoint
from vlc_service.checkpoint_files import default_checkpoint
from vlc_trainer.data import DatasetError
from vlc_trainer.harden import HardenLog, main
from vlc_trainer.harden_cli import Args
from vlc_trainer.loop.archive import EpisodeArchive
from vlc_trainer.loop.ring import OnPolicyEpisode
from vlc_trainer.loop_cli import RoundSettings
from vlc_trainer.search.options import SearchOptions

TINY = dict(
    tasks="reach-v3,drawer-open-v3", mine_tasks=("reach-v3",), keep_plans=2, progress=False,
    search=SearchOptions(segments=2, hold=50, population=4, generations=1, frame_every=25, workers=0),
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
    assert first["mined_total"] == mined and first["pairs"] == 1
    assert first["mined_experts"] == 1  # reach's expert succeeds within the 100 steps
    assert mined >= 1 and first["gate_passed"]  # at least the expert's; gate_margin 1 keeps the round
    pairs = (out / "pairs.jsonl").read_text().splitlines()
    assert [(json.loads(p)["round"], json.loads(p)["scene"]["index"]) for p in pairs] == [(1, 0)]
    assert json.loads(pairs[0])["scene"]["mt1_seed"] == 20_000 * 100_000  # the mining seed's scenes
    assert (out / first["published"] / "model.safetensors").is_file() and first["version"].startswith("vlc-")
    published, published_config = checkpoint.load(out / first["published"])
    _, config = checkpoint.load(start)
    assert published_config.loop == {"round": 1, "from": config.version, "by": "vlc-harden"}  # no caption gate asked
    assert published_config.selected is None  # the round trained every weight: the start's step is not its
    episodes = _archive(out, config).load()
    assert len(episodes) == mined and all(isinstance(e, OnPolicyEpisode) for e in episodes)
    assert all(e.episode.frozen.shape[0] == len(e.episode.scores) == 5 for e in episodes)  # 100 steps, every 25th
    assert {e.record.policy for e in episodes} <= {"mined-negative", "mined-positive", "mined-expert"}

    # A round cut short after its searches: the rerun reuses them and mines again, without doubling the mined set.
    (out / "rounds.jsonl").write_text((out / "rounds.jsonl").read_text().splitlines()[0] + "\n")
    main(Args(checkpoint=start, data=(data,), out=out, rounds=1, **TINY))
    assert (out / "pairs.jsonl").read_text().splitlines() == pairs
    assert len(_archive(out, config).load()) == mined

    again = main(Args(checkpoint=start, data=(data,), out=out, rounds=2, **TINY))  # resumes: only round 2 runs
    entries = [json.loads(line) for line in (out / "rounds.jsonl").read_text().splitlines()]
    assert [e["round"] for e in entries] == [0, 1, 2] and again["rounds"] == 2
    pairs = [json.loads(line) for line in (out / "pairs.jsonl").read_text().splitlines()]
    assert [p["scene"]["index"] for p in pairs] == [0, 1]  # each round mines a fresh scene
    assert pairs[1]["model_version"] == entries[1]["version"]  # round 2 searched against round 1's critic
    assert main(Args(checkpoint=start, data=(data,), out=out, rounds=2, **TINY))["rounds"] == 2  # nothing left
    assert (out / "rounds.png").stat().st_size > 1000  # the rounds' curve


def _archive(out, config):
    spec = json.loads((out / "mined" / "dataset.json").read_text())["feature_spec"]
    return EpisodeArchive(out / "mined", config.render, spec, 512, name="mined", resume=True)


def test_mining_never_touches_the_evaluation_scenes_or_a_task_the_critic_never_trained_on():
    held_out = default_checkpoint().with_name("vlc-mw40")  # only its config.json is read: MW10 was held out of it
    with pytest.raises(ValueError, match="evaluation scenes"):
        Args(checkpoint=held_out, data=(), scene_seed=10_000)
    with pytest.raises(ValueError, match="never trained on"):
        Args(checkpoint=held_out, data=(), mine_tasks=("door-close-v3", "door-open-v3"))
    with pytest.raises(ValueError, match="critic"):
        Args(checkpoint=held_out, data=(), mine_tasks=("door-close-v3",), objectives=("dense",))
    assert Args(checkpoint=held_out, data=(), mine_tasks=("door-close-v3",)).rounds == 3


def _entities(rrd) -> dict[str, int]:
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    for chunk in RrdReader(rrd).stream():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    return rows


def test_the_rounds_log_goes_to_rerun_too_and_a_rerun_replays_the_earlier_rounds(tmp_path):
    out = tmp_path / "run"
    log = HardenLog(out, f"save:{tmp_path / 'first.rrd'}")
    log.write({"round": 0, "version": "vlc-0", "val_r1": 0.9})
    log.write({"round": 1, "val_r1": 0.95, "gate_passed": True, "success_at_optimum": None, "by_task": {"a": 1}})
    log.close()
    first = _entities(tmp_path / "first.rrd")
    assert first["/harden/val_r1"] == 2 and first["/harden/round"] == 2
    assert not {"/harden/gate_passed", "/harden/success_at_optimum", "/harden/by_task", "/harden/version"} & set(first)

    log = HardenLog(out, f"save:{tmp_path / 'second.rrd'}")  # a resumed run: its recording starts with rounds 0-1
    assert log.finished_rounds == 1
    log.write({"round": 2, "val_r1": 0.97})
    log.close()
    assert _entities(tmp_path / "second.rrd")["/harden/val_r1"] == 3
    assert [json.loads(line)["round"] for line in (out / "rounds.jsonl").read_text().splitlines()] == [0, 1, 2]
    with pytest.raises(ValueError, match="save:PATH or connect:URL"):
        Args(checkpoint=default_checkpoint(), data=(), rerun="rounds.rrd")


def _mined_set(out, critic, config, outcomes, policy=None):
    """OUT/mined holding one episode per outcome (a success's first frame, or -1), random frames
    (`policy`: the records' policy, e.g. mined-positive as vlc-harden writes its finds)."""
    from vlc_service.episodes import FinishedEpisode
    from vlc_service.model.feature_spec import feature_spec
    from vlc_trainer.harden import frozen_features
    from vlc_trainer.loop.ring import record_of

    spec = feature_spec(critic, config.render)
    archive = EpisodeArchive(
        out / "mined", config.render, spec, 512, created_by="vlc-harden", name="mined", resume=True
    )
    rng = np.random.default_rng(0)
    for i, first in enumerate(outcomes):
        frames = rng.integers(0, 256, (6, config.render.height, config.render.width, 3), dtype=np.uint8)
        done = FinishedEpisode("vlc-harden", f"e{i}", caption_of("reach-v3"), config.version,
                               frozen_features(critic, frames), np.zeros(6, np.float32), first, spec)  # fmt: skip
        record = record_of(done, i) if policy is None else dataclasses.replace(record_of(done, i), policy=policy)
        archive.add(OnPolicyEpisode(record, done, i))


def test_retraining_trains_the_start_once_on_the_whole_mined_set_and_a_rerun_keeps_it(tiny_tower, tmp_path):
    from vlc_trainer.harden import retrain

    data, start = tiny_tower
    critic, config = checkpoint.load(start)
    out = tmp_path / "harden"
    args = Args(checkpoint=start, data=(data,), out=out, retrain_steps=2, **TINY)
    with pytest.raises(DatasetError, match="no mined episodes"):
        retrain(args)
    _mined_set(out, critic, config, [3, -1, -1])
    entry = retrain(args)
    assert entry["mined"] == 3 and entry["from"] == config.version and entry["gate_passed"]
    assert entry["settings"]["steps_per_round"] == 2 and entry["reference"]["val_r1"] == entry["reference_val_r1"]
    retrained, retrained_config = checkpoint.load(out / "retrained")
    assert retrained_config.version == entry["version"] != config.version  # trained: new weights
    assert json.loads((out / "retrained.json").read_text())["version"] == entry["version"]
    assert retrain(args)["time"] == entry["time"]  # the same settings: the retraining is kept, not redone
    assert retrain(dataclasses.replace(args, retrain_steps=3))["time"] != entry["time"]  # other settings: redone


def test_rounds_zero_only_retrains_on_what_out_mined_holds(tiny_tower, tmp_path):
    """--rounds 0 --retrain-steps N: a mined set written by someone else (scripts/mine_policies.py),
    trained on with no server started and no round logged; --rounds 0 alone is refused."""
    data, start = tiny_tower
    critic, config = checkpoint.load(start)
    out = tmp_path / "harden"
    _mined_set(out, critic, config, [3, -1], policy="mined-positive")
    summary = main(Args(checkpoint=start, data=(data,), out=out, rounds=0, retrain_steps=2, **TINY))
    assert (
        summary["rounds"] == 0 and summary["serving"] == str(start) and summary["retrained"] == str(out / "retrained")
    )
    assert json.loads((out / "retrained.json").read_text())["mined"] == 2 and not (out / "pairs.jsonl").exists()
    with pytest.raises(ValueError, match="--rounds must be >= 1, or 0 with --retrain-steps"):
        Args(checkpoint=start, data=(data,), out=out, rounds=0, **TINY)


def test_a_rerun_with_every_round_done_retrains_with_another_recipe_without_loading_the_rounds_weights(tiny_tower,
                                                                                                         tmp_path):  # fmt: skip
    """Rounds tuned the caption token; a rerun with --round.tune captions-deep only retrains (deep)
    on their finds: the rounds' token checkpoint is not loaded into the deep critic."""
    from vlc_trainer.loop.caption_tuning import with_tuned_captions

    data, start = tiny_tower
    critic, config = checkpoint.load(start)
    out = tmp_path / "harden"
    _mined_set(out, critic, config, [3, -1, -1])
    token = with_tuned_captions(critic, config.captions)
    extra = {"render": config.render, "tasks": list(config.tasks), "captions": list(config.captions)}
    checkpoint.save(out / "published" / "round-0001", token, extra=extra)
    log = [
        {"round": 0, "version": config.version},
        {"round": 1, "gate_passed": True, "published": "published/round-0001"},
    ]
    (out / "rounds.jsonl").write_text("".join(json.dumps(e) + "\n" for e in log))
    deep = dataclasses.replace(TINY["round"], tune="captions-deep", caption_lr=0.1)
    summary = main(Args(checkpoint=start, data=(data,), out=out, rounds=1, retrain_steps=2, **{**TINY, "round": deep}))
    assert summary["rounds"] == 1 and summary["serving"] == str(out / "published" / "round-0001")
    retrained, retrained_config = checkpoint.load(out / "retrained")
    assert retrained_config.model.caption_adapter == "deep" and len(retrained.caption_parameters()) == 3
    assert retrained_config.selected == config.selected  # only captions tuned: the start's step describes the rest


def test_retraining_that_fails_a_gate_saves_no_weights(tiny_tower, tmp_path, monkeypatch):
    from vlc_trainer.harden import retrain
    from vlc_trainer.loop.rounds import RoundTrainer

    data, start = tiny_tower
    critic, config = checkpoint.load(start)
    out = tmp_path / "harden"
    _mined_set(out, critic, config, [3, -1])
    real, calls = RoundTrainer.validate, []

    def validate(self):  # the starting checkpoint's R@1 made unreachable: the retrained critic falls short
        calls.append(1)
        return {**real(self), "val_r1": 2.0} if len(calls) == 1 else real(self)

    monkeypatch.setattr(RoundTrainer, "validate", validate)
    strict = dataclasses.replace(TINY["round"], gate_margin=0.05)
    entry = retrain(Args(checkpoint=start, data=(data,), out=out, retrain_steps=2, **{**TINY, "round": strict}))
    assert not entry["gate_passed"] and "version" not in entry and entry["reference_val_r1"] == 2.0
    assert not (out / "retrained").exists() and (out / "retrained.json").exists()


def test_a_rerun_reuses_only_the_searches_made_with_its_own_settings(tmp_path):
    from vlc_trainer.harden import search_key, searched_pairs

    held_out = default_checkpoint().with_name("vlc-mw40")
    args = Args(checkpoint=held_out, data=(), mine_tasks=("door-close-v3",))
    key = search_key(args)
    assert key["objectives"] == ["critic", "critic+sparse", "dense"] and key["generations"] == 5
    wider = search_key(dataclasses.replace(args, search=SearchOptions(generations=2)))
    assert wider != key
    assert "plan_space" not in key  # held plans, as every pair searched before waypoints: those still match
    assert (
        search_key(dataclasses.replace(args, search=SearchOptions(plan_space="waypoints")))["plan_space"] == "waypoints"
    )

    def pair(index, **extra):
        return {"task": "door-close-v3", "scene": {"mt1_seed": 7, "index": index}, "round": 1,
                "model_version": "vlc-a", **extra}  # fmt: skip

    lines = [pair(0, search=key), pair(1, search=wider), pair(2), pair(3, search=key, round=2)]
    path = tmp_path / "pairs.jsonl"
    path.write_text("".join(json.dumps(p) + "\n" for p in lines) + '{"torn')
    found = searched_pairs(path, 1, "vlc-a", key)
    # not the other settings' nor round 2's; pair 2 was written before pairs carried their settings
    assert sorted(index for _, _, index in found) == [0, 2]
    assert searched_pairs(path, 1, "vlc-b", key) == {}  # another critic's searches never count


@pytest.mark.parametrize("tune", ["captions", "captions-deep"])
def test_caption_tuning_retrains_only_the_mined_captions_offset_and_scores_the_others_as_before(tiny_tower, tmp_path,
                                                                                                tune):  # fmt: skip
    import torch

    from vlc_trainer.harden import retrain

    data, start = tiny_tower
    critic, config = checkpoint.load(start)
    out = tmp_path / "harden"
    _mined_set(out, critic, config, [3, -1, -1])
    tuned = dataclasses.replace(TINY["round"], tune=tune, caption_lr=0.1)
    entry = retrain(Args(checkpoint=start, data=(data,), out=out, retrain_steps=3, **{**TINY, "round": tuned}))
    assert entry["gate_passed"] and entry["settings"]["tune"] == tune
    retrained, retrained_config = checkpoint.load(out / "retrained")
    assert set(retrained_config.model.tuned_captions) == set(config.captions)
    assert retrained_config.model.caption_adapter == ("deep" if tune == "captions-deep" else "token")
    mined, other = caption_of("reach-v3"), caption_of("drawer-open-v3")
    own = retrained.caption_parameters()
    assert len(own) == (3 if tune == "captions-deep" else 1)
    for name, parameter in own.items():  # every part of the mined caption's adapter learnt, no other caption's
        rows = dict(zip(retrained_config.model.tuned_captions, parameter, strict=True))
        assert rows[mined].abs().sum() > 0 and rows[other].abs().sum() == 0, name
    old = {k: v for k, v in critic.state_dict().items()}
    new = {k: v for k, v in retrained.state_dict().items() if k not in own}
    assert all(torch.equal(old[k], new[k]) for k in old)  # nothing else trained
    videos, _ = critic.fake_batch(2, size=config.render.width)
    with torch.no_grad():
        torch.testing.assert_close(retrained(videos, [other] * 2), critic(videos, [other] * 2), rtol=0, atol=0)
        assert not torch.equal(retrained(videos, [mined] * 2), critic(videos, [mined] * 2))


@pytest.mark.parametrize("tune_successes", [False, True])
def test_a_caption_whose_finds_are_all_successes_is_tuned_only_when_asked(tiny_tower, tmp_path, tune_successes):
    from vlc_trainer.harden import retrain

    data, start = tiny_tower
    critic, config = checkpoint.load(start)
    out = tmp_path / "harden"
    _mined_set(out, critic, config, [2, 3], policy="mined-positive")  # successes the searches reached, no exploit
    tuned = dataclasses.replace(TINY["round"], tune="captions", caption_lr=0.1)
    args = Args(checkpoint=start, data=(data,), out=out, retrain_steps=3, tune_mined_successes=tune_successes,
                **{**TINY, "round": tuned})  # fmt: skip
    entry = retrain(args)
    assert entry["gate_passed"] and entry["settings"].get("tune_mined_successes", False) == tune_successes
    retrained, retrained_config = checkpoint.load(out / "retrained")
    (parameter,) = retrained.caption_parameters().values()
    rows = dict(zip(retrained_config.model.tuned_captions, parameter, strict=True))
    assert bool(rows[caption_of("reach-v3")].abs().sum() > 0) == tune_successes  # the round's own rule: failures only
