"""One round of the loop on on-policy episodes, its selection gate and its anchor: a tiny tower
critic, the tiny real dataset for training and a shared-scene one (real Meta-World, real rendering at 32 px) for the gate."""

import numpy as np
import pytest
import torch

from vlc_service import checkpoint
from vlc_trainer.data import DatasetError
from vlc_trainer.datagen.cli import main as datagen
from vlc_trainer.eval import Args as EvalArgs
from vlc_trainer.eval import main as evaluate
from vlc_trainer.loop.gate import SelectionGate
from vlc_trainer.loop.main import offline_part
from vlc_trainer.loop.rounds import RoundTrainer
from vlc_trainer.loop_cli import Args
from vlc_trainer.train import PairScorer, optimizer_for


@pytest.fixture(scope="module")
def gate_data(tiny_args, tmp_path_factory):
    """Two tasks, two shared scenes each: an expert and a noisy episode per scene."""
    out = tmp_path_factory.mktemp("gate") / "gate"
    datagen(tiny_args(out, successes=2, failures=2, stopped=0, scenes=2, seed=3))
    return out


def trainer_for(tiny_tower, tmp_path, **settings) -> RoundTrainer:
    data, ckpt = tiny_tower
    critic, config = checkpoint.load(ckpt)
    args = Args(checkpoint=ckpt, data=(data,), out=tmp_path, tasks="reach-v3,drawer-open-v3", captions_per_batch=2,
                failures_per_batch=2, on_policy_failures=2, val_fraction=0.3, progress=False, **settings)  # fmt: skip
    rng = np.random.default_rng(0)
    _, sampler, store, val, captions = offline_part(args, critic, config, rng)
    optimizer = optimizer_for(critic, args.lr, args.weight_decay)
    return RoundTrainer(critic.train(), optimizer, sampler, store, sampler.by_caption, val, captions, args, rng)


def test_the_gate_measures_what_vlc_eval_calls_selection(tiny_tower, gate_data, tmp_path):
    _, ckpt = tiny_tower
    critic, config = checkpoint.load(ckpt)
    critic.train()
    gate = SelectionGate(critic, (gate_data,), list(config.captions))
    summary = evaluate(EvalArgs(checkpoint=ckpt, data=gate_data, tasks="reach-v3,drawer-open-v3", progress=False))
    assert gate.groups and 0 <= gate(critic) <= 1
    assert gate(critic) == pytest.approx(summary["mean"]["selection"])
    assert critic.training  # as it was: the gate scores without dropout, then puts it back


def test_gate_data_without_an_expert_success_of_the_critics_captions_is_refused(tiny_tower, gate_data):
    critic, _ = checkpoint.load(tiny_tower[1])
    with pytest.raises(DatasetError, match="no expert success"):
        SelectionGate(critic, (gate_data,), ["Some task no dataset holds"])


def test_a_round_that_loses_selection_on_the_gate_data_is_dropped(tiny_tower, gate_data, tmp_path):
    trainer = trainer_for(tiny_tower, tmp_path, gate_data=(gate_data,), steps_per_round=2, lr=0.05)
    assert 0 <= trainer.reference["gate_selection"] <= 1
    trainer.reference = {**trainer.reference, "gate_selection": 2.0}  # unreachable: the round falls short
    before = {k: v.clone() for k, v in trainer.critic.state_dict().items()}
    entry, _ = trainer.run([], [])
    assert entry["val_r1"] >= entry["reference_val_r1"] - 0.05 or np.isnan(entry["val_r1"])  # R@1 alone would pass
    assert not entry["gate_passed"] and entry["reference_gate_selection"] == 2.0
    for key, value in trainer.critic.state_dict().items():
        torch.testing.assert_close(value, before[key], msg=key)


@torch.no_grad()
def score_drift(trainer: RoundTrainer, start, batch) -> float:
    """Mean squared difference of the offline batch's logits from the starting checkpoint's."""
    videos = torch.from_numpy(batch.videos)
    trainer.critic.eval()
    now, _ = trainer.scorer(videos, batch.captions)  # (C, V, T)
    then, scale = PairScorer(start)(videos, batch.captions)  # (C, V, T), ()
    return float(((now - then) * scale).pow(2).mean())


def test_the_anchor_holds_the_offline_scores_near_the_starting_checkpoints(tiny_tower, tmp_path):
    free = trainer_for(tiny_tower, tmp_path / "free", steps_per_round=40, lr=1e-3, gate_margin=1.0)
    held = trainer_for(tiny_tower, tmp_path / "held", steps_per_round=40, lr=1e-3, gate_margin=1.0, anchor=10.0)
    start, _ = checkpoint.load(tiny_tower[1])
    batch = free.offline_sampler.sample()
    torch.manual_seed(0)
    free_entry, _ = free.run([], [])
    torch.manual_seed(0)
    held_entry, _ = held.run([], [])
    assert free_entry["anchor_last"] is None and held_entry["anchor_last"] > 0
    assert score_drift(held, start, batch) < 0.5 * score_drift(free, start, batch)


def test_the_anchor_compares_like_with_like_at_the_start(tiny_tower, tmp_path):
    """Dropout off for the anchored batch: the frozen copy and the critic agree exactly before a step."""
    trainer = trainer_for(tiny_tower, tmp_path, anchor=1.0)
    loss, parts = trainer._batch_loss(trainer.offline_sampler.sample(), 33.0, anchored=True)
    assert parts["anchor"] == 0.0 and trainer.critic.training


def test_the_anchor_can_leave_the_on_policy_captions_free(tiny_tower, tmp_path):
    trainer = trainer_for(tiny_tower, tmp_path, anchor=1.0, anchor_on_policy_captions=False)
    batch = trainer.offline_sampler.sample()
    trainer.free_captions = set(batch.captions)  # every row's caption mined: nothing is held
    _, parts = trainer._batch_loss(batch, 33.0, anchored=True)
    assert "anchor" not in parts
    trainer.free_captions = set(batch.captions[1:])
    _, parts = trainer._batch_loss(batch, 33.0, anchored=True)
    assert parts["anchor"] == 0.0  # the first row held, at the start equal to the frozen copy's


@pytest.mark.parametrize("tune", ["captions", "captions-deep"])
def test_the_caption_gate_puts_back_the_offset_of_a_caption_whose_own_gate_figures_fell(
    tiny_tower, gate_data, tmp_path, tune
):
    from vlc_client.tasks import caption_of
    from vlc_trainer.loop.main import round_trainer

    data, ckpt = tiny_tower
    args = Args(checkpoint=ckpt, data=(data,), out=tmp_path, tasks="reach-v3,drawer-open-v3", captions_per_batch=2,
                failures_per_batch=2, on_policy_failures=2, val_fraction=0.3, progress=False, tune=tune,
                gate_data=(gate_data,), caption_gate_margin=0.0, steps_per_round=1)  # fmt: skip
    trainer, _ = round_trainer(args)
    entry, _ = trainer.run([], [])  # a round without failures tunes no caption: none to put back
    assert entry["captions_reverted"] == []
    reach, drawer = caption_of("reach-v3"), caption_of("drawer-open-v3")
    for caption in (reach, drawer):  # the starting checkpoint's own figures, per caption, on the gate scenes
        figures = trainer.reference_captions[caption]
        assert -1 <= figures["voc_success"] <= 1 and 0 <= figures["selection"] <= 1
    rows = {c: trainer.critic.caption_rows[c] for c in (reach, drawer)}
    own = trainer.critic.caption_parameters()
    assert len(own) == (3 if tune == "captions-deep" else 1)
    with torch.no_grad():
        for parameter in own.values():  # what a round's steps did to two captions
            parameter[rows[reach]] += 3.0
            parameter[rows[drawer]] += 3.0
    trainer.round_captions = {reach, drawer}
    trainer.reference_captions = {reach: {"voc_success": 2.0, "selection": 2.0},  # unreachable: reach fell
                                  drawer: {"voc_success": -2.0, "selection": -2.0}}  # cannot fall: drawer held  # fmt: skip
    assert trainer._caption_gate() == [reach]
    for name, parameter in own.items():
        offsets = parameter.detach()
        assert offsets[rows[reach]].abs().sum() == 0, name  # back to the round's start
        assert torch.allclose(offsets[rows[drawer]], torch.full_like(offsets[rows[drawer]], 3.0)), name  # kept
    with pytest.raises(ValueError, match="caption-gate-margin"):
        Args(checkpoint=ckpt, data=(data,), caption_gate_margin=0.1)  # needs --tune captions and --gate-data


def test_token_tuning_of_a_deep_critic_trains_only_its_token_offsets(tiny_tower, tmp_path):
    """--tune captions on a checkpoint that already has the deep adapter (the shipped cascade) keeps
    its layer and head rows as they are: the round's optimizer holds the token offsets alone,
    while captions-deep holds all three."""
    from vlc_trainer.loop.caption_tuning import with_tuned_captions
    from vlc_trainer.loop.main import round_trainer

    data, ckpt = tiny_tower
    critic, config = checkpoint.load(ckpt)
    deep = with_tuned_captions(critic, config.captions, "deep")
    extra = {"render": config.render, "tasks": list(config.tasks), "captions": list(config.captions)}
    checkpoint.save(tmp_path / "deep", deep, extra=extra)
    trained = {}
    for tune in ("captions", "captions-deep"):
        args = Args(checkpoint=tmp_path / "deep", data=(data,), out=tmp_path / tune, tasks="reach-v3,drawer-open-v3",
                    captions_per_batch=2, failures_per_batch=2, val_fraction=0.3, progress=False, tune=tune)  # fmt: skip
        trainer, _ = round_trainer(args)
        own = trainer.critic.caption_parameters()
        assert set(own) == {"caption_offsets", "caption_layer_offsets", "caption_head_offsets"}  # still deep
        held = {id(p) for group in trainer.optimizer.param_groups for p in group["params"]}
        trained[tune] = {name for name, p in own.items() if id(p) in held and p.requires_grad}
    assert trained == {"captions": {"caption_offsets"}, "captions-deep": set(own)}


@pytest.mark.slow  # two subprocesses, each loading torch and scoring the gate scenes
def test_the_caption_gate_script_reverts_what_fell_and_keeps_the_start_s_selected_step(tiny_tower, gate_data, tmp_path):
    """scripts/caption_gate.py as a real subprocess on a checkpoint with one moved caption: a
    margin nothing can fall by keeps its offset, one everything falls by puts it back; both
    record what they did in config.json and caption-gate.json; a bad --save is refused."""
    import dataclasses
    import json
    import pathlib
    import subprocess
    import sys

    from vlc_client.tasks import caption_of
    from vlc_service.model import Critic

    _, start = tiny_tower
    critic, config = checkpoint.load(start)
    reach = caption_of("reach-v3")
    tuned = Critic(dataclasses.replace(critic.config, tuned_captions=(reach, caption_of("drawer-open-v3"))))
    tuned.load_state_dict(critic.state_dict(), strict=False)
    with torch.no_grad():
        tuned.caption_offsets[tuned.caption_rows[reach]] += 3.0
    extra = {"render": config.render, "tasks": list(config.tasks), "captions": list(config.captions),
             "loop": {"by": "vlc-harden", "from": config.version, "round": 1}}  # fmt: skip
    checkpoint.save(tmp_path / "tuned", tuned, extra=extra)
    script = pathlib.Path(__file__).parents[3] / "scripts" / "caption_gate.py"

    def gate(margin: str, save: pathlib.Path) -> subprocess.CompletedProcess:
        argv = [sys.executable, str(script), str(tmp_path / "tuned"), "--start", str(start), "--gate-data",
                str(gate_data), "--margin", margin, "--save", str(save)]  # fmt: skip
        return subprocess.run(argv, capture_output=True, text=True, timeout=300)

    for margin, reverted in (("10", []), ("-10", [reach])):
        run = gate(margin, tmp_path / f"gated{margin}")
        assert run.returncode == 0, run.stderr[-2000:]
        report = json.loads((tmp_path / f"gated{margin}" / "caption-gate.json").read_text())
        assert report["reverted"] == reverted and set(report["figures"]) == {reach}  # only the moved caption
        gated, gated_config = checkpoint.load(tmp_path / f"gated{margin}")
        assert gated_config.version == report["version"] == json.loads(run.stdout)["version"]
        assert gated_config.loop == {**extra["loop"], "caption_gate": {"margin": float(margin), "reverted": reverted}}
        assert gated_config.selected == config.selected is not None  # the other weights are the start's
        assert gated.caption_offsets[gated.caption_rows[reach]].abs().sum().item() == (0.0 if reverted else 3.0 * 32)
    refused = gate("0.1", tmp_path / "tuned")
    assert refused.returncode == 2 and "--save must be a new directory" in refused.stderr


def test_a_caption_that_falls_takes_the_first_fallback_that_holds_for_it_else_the_start_s_rows():
    """gate_captions on tiny in-memory critics and a gate whose figures are set per critic: a
    caption that holds keeps its rows, one that falls takes a fallback's rows where that fallback
    moved it and holds, else the start's (zero); a figure that rises never counts as a fall, and
    others_kept falls like the others (a caption claiming another task's videos)."""
    import dataclasses

    from vlc_service.model import Critic, ModelConfig
    from vlc_trainer.loop.caption_tuning import with_tuned_captions
    from vlc_trainer.loop.gate import captions_that_fell, gate_captions

    captions = ["kept", "from fallback", "put back", "claims others"]
    start = with_tuned_captions(Critic(ModelConfig.tiny()), captions, "deep")
    tuned, fallback = (with_tuned_captions(start, captions) for _ in range(2))
    with torch.no_grad():
        for parameter in tuned.caption_parameters().values():
            parameter[:] = 1.0  # every caption moved
        for parameter in fallback.caption_parameters().values():
            parameter[fallback.caption_rows["from fallback"]] = 2.0
    held = {"voc_success": 0.9, "selection": 1.0, "others_kept": 1.0}
    fell = {"kept": held, "from fallback": {**held, "selection": 0.5}, "put back": {**held, "voc_success": 0.5},
            "claims others": {**held, "others_kept": 0.0}}  # fmt: skip

    class Gate:
        def per_caption(self, critic, asked):
            figures = fell if critic is tuned else {c: held for c in captions}
            return {c: figures[c] for c in asked}

    put_back, taken, figures = gate_captions(Gate(), tuned, start, [fallback], margin=0.1)
    assert put_back == ["claims others", "put back"] and taken == {"from fallback": 0}
    rows = {name: dict(zip(tuned.config.tuned_captions, p.detach(), strict=True))
            for name, p in tuned.caption_parameters().items()}  # fmt: skip
    for name, row in rows.items():
        assert torch.all(row["kept"] == 1.0) and torch.all(row["from fallback"] == 2.0), name
        assert torch.all(row["put back"] == 0.0) and torch.all(row["claims others"] == 0.0), name
    assert figures["from fallback"]["tuned"] == held and figures["kept"]["start"] == held
    assert captions_that_fell({"a": held}, {"a": {**held, "selection": 2.0}}, 0.1) == []  # a rise is no fall
    assert (
        captions_that_fell({"a": {"selection": 1.0}}, {"a": held | {"others_kept": 0.0}}, 0.1) == []
    )  # not measured before
    with pytest.raises(ValueError, match="cannot be tuned as a token"):
        with_tuned_captions(start, captions, "token")
    assert dataclasses.replace(tuned.config, caption_adapter="deep") == tuned.config


def on_policy_episodes(critic, render, caption: str, outcomes: list[int], steps: int = 9) -> list:
    """Finished episodes of `caption` as the server would publish them (random frozen features of
    the critic's own width), kept by a ring: `outcomes` their first success steps (-1: failed)."""
    from vlc_service.episodes import FinishedEpisode
    from vlc_service.model.feature_spec import feature_spec
    from vlc_trainer.loop.ring import EpisodeRing

    spec = feature_spec(critic, render)
    ring = EpisodeRing(8, spec)
    width = critic.encode_frozen(torch.zeros(1, 32, 32, 3, dtype=torch.uint8)).shape[1:]  # one frame's feature
    for i, success_at in enumerate(outcomes):
        frozen = np.random.default_rng(i).standard_normal((steps, *width)).astype(np.float16)  # (T + 1, ...)
        ring.add(FinishedEpisode("a0", f"e{i}", caption, "vlc-x", frozen, np.zeros(steps, np.float32), success_at,
                                 spec))  # fmt: skip
    return ring.episodes()


def test_one_round_on_on_policy_episodes_trains_measures_and_publishes(tiny_tower, tmp_path):
    """The loop's round in the quick tier: on-policy batches beside offline ones, the rankings before
    and after, the gate, and the published weights that the next round starts from."""
    from vlc_client.tasks import caption_of

    trainer = trainer_for(tiny_tower, tmp_path, steps_per_round=3, lr=1e-3, gate_margin=1.0)
    render = checkpoint.load(tiny_tower[1])[1].render
    episodes = on_policy_episodes(trainer.critic, render, caption_of("reach-v3"), [4, -1, -1])
    before = {k: v.clone() for k, v in trainer.critic.state_dict().items()}
    entry, scores = trainer.run(episodes, episodes)
    assert (entry["episodes"], entry["new_episodes"], entry["new_successes"]) == (3, 3, 1)
    assert 0 <= entry["ranking_before"] <= 1 and 0 <= entry["ranking_after"] <= 1
    assert entry["served_ranking_new"] == 0.5  # the server's scores were all zero: every pair a tie
    assert entry["gate_passed"] and np.isfinite(entry["loss_first"]) and np.isfinite(entry["own_rise_last"])
    assert [s.shape for s in scores] == [(9,)] * 3
    moved = [k for k, v in trainer.critic.state_dict().items() if not torch.equal(v, before[k])]
    assert moved, "the round trained nothing"
    for key, value in trainer.published_state.items():  # what the next round starts from: this round's weights
        torch.testing.assert_close(value, trainer.critic.state_dict()[key], msg=key)
