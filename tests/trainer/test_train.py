"""vlc-train on the tiny real dataset with a tiny model: runs, saves, resumes exactly."""

import dataclasses
import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest
import torch

from vlc_client.render_spec import RenderSpec
from vlc_service import checkpoint
from vlc_service.model import Critic, ModelConfig
from vlc_trainer.data import Dataset
from vlc_trainer.train import Args, main, optimizer_for, param_groups, scale_lr

TASKS = "reach-v3,drawer-open-v3"


def args(data, out, **overrides):
    base = dict(data=(data,), out=out, tasks=TASKS, steps=4, captions_per_batch=2, failures_per_batch=2,
                eval_every=2, val_fraction=0.3, model=ModelConfig.tiny(), progress=False, seed=0)  # fmt: skip
    return Args(**{**base, **overrides})


def weights(path):
    model, _ = checkpoint.load(path)
    return model.state_dict()


def test_two_steps_then_resume_equals_four_straight(tiny_dataset, tmp_path):
    straight = main(args(tiny_dataset, tmp_path / "straight"))
    assert [h["step"] for h in straight["history"]] == [2, 4]
    first = main(args(tiny_dataset, tmp_path / "split", stop_at=2))
    assert first["history"][-1]["step"] == 2
    resumed = main(args(tiny_dataset, tmp_path / "split"))
    assert resumed["resumed_from"] == 2 and resumed["history"][-1]["step"] == 4
    a, b = weights(tmp_path / "straight" / "last"), weights(tmp_path / "split" / "last")
    for key in a:
        torch.testing.assert_close(a[key], b[key], msg=key)


def test_checkpoints_record_what_serving_needs(tiny_dataset, tmp_path):
    summary = main(args(tiny_dataset, tmp_path / "run", steps=2))
    assert summary["history"][-1]["loss"] > 0
    config = checkpoint.read_config(tmp_path / "run" / "best")
    assert config.render.width == 32 and config.render.camera == "corner"
    assert list(config.tasks) == sorted(TASKS.split(",")) and "Open a drawer" in config.captions
    assert "val_video_to_text" in config.selected
    lines = (tmp_path / "run" / "history.jsonl").read_text().splitlines()
    assert json.loads(lines[-1])["step"] == 2


def test_lightly_tuned_text_layers_train_at_their_own_learning_rate(tiny_dataset, tmp_path):
    model = ModelConfig(cnn_channels=(8,), width=32, heads=2, text_tune_layers=1)
    main(args(tiny_dataset, tmp_path / "run", steps=2, model=model, lr=1e-3))
    trained = weights(tmp_path / "run" / "last")
    from vlc_service.model.encoders import minilm

    start = minilm().model.encoder.layer[5].state_dict()
    moved = {k: (trained[f"text_top.layers.0.{k}"] - v).abs().max().item() for k, v in start.items()}
    assert max(moved.values()) > 0  # the top layer learned
    critic = Critic(model)
    groups = param_groups(critic)
    assert [g["lr_scale"] for g in groups] == [1.0, 0.1]
    assert sum(len(g["params"]) for g in groups) == len(list(critic.parameters()))
    assert {id(p) for p in groups[1]["params"]} == {id(p) for p in critic.text_top.parameters()}


def test_training_lowers_the_loss(tiny_dataset, tmp_path):
    torch.manual_seed(0)
    summary = main(args(tiny_dataset, tmp_path / "run", steps=60, eval_every=30, augment=False, lr=3e-3, alpha=1.0))
    first, last = summary["history"][0], summary["history"][-1]
    assert last["contrastive"] < first["contrastive"] or last["val_video_to_text"] < first["val_video_to_text"]


def test_the_checkpoint_records_the_render_spec_of_its_data(tiny_dataset, tmp_path):
    main(args(tiny_dataset, tmp_path / "run", steps=2))
    config = checkpoint.read_config(tmp_path / "run" / "best")
    assert config.render == RenderSpec.from_dict(Dataset(tiny_dataset).info["render"])
    assert "image_size" not in config.to_dict()["model"]  # the render spec is the one owner of the size


@pytest.mark.slow
def test_bad_input(tiny_dataset, tmp_path):
    with pytest.raises(Exception, match="no episodes of the tasks"):
        main(args(tiny_dataset, tmp_path / "r", tasks="assembly-v3"))
    exe = pathlib.Path(sys.executable).with_name("vlc-train")
    done = subprocess.run([str(exe), "--data", str(tmp_path / "nope"), "--out", str(tmp_path / "r")],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert done.returncode == 2 and "is not a VLC dataset" in done.stderr


@pytest.mark.slow
def test_torchrun_ddp_on_two_cpu_processes(tiny_dataset, tmp_path):
    # DDP with the gloo backend, as several GPUs would run it with nccl.
    torchrun = pathlib.Path(sys.executable).with_name("torchrun")
    argv = [str(torchrun), "--nproc-per-node", "2", "-m", "vlc_trainer.train", "--data", str(tiny_dataset),
            "--out", str(tmp_path / "ddp"), "--tasks", TASKS, "--steps", "2", "--captions-per-batch", "2",
            "--failures-per-batch", "2", "--eval-every", "2", "--val-fraction", "0.3", "--no-progress",
            "--model.image-encoder", "cnn", "--model.text-encoder", "hashed",
            "--model.width", "32", "--model.heads", "2"]  # fmt: skip
    done = subprocess.run(argv, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr[-2000:]
    assert json.loads((tmp_path / "ddp" / "history.jsonl").read_text().splitlines()[-1])["step"] == 2
    checkpoint.load(tmp_path / "ddp" / "best")


def test_loss_curves_to_rerun(tiny_dataset, tmp_path):
    rrd = tmp_path / "train.rrd"
    main(args(tiny_dataset, tmp_path / "run", steps=2, rerun=f"save:{rrd}"))
    assert rrd.exists() and rrd.stat().st_size > 0
    with pytest.raises(ValueError, match="save:PATH or connect:URL"):
        args(tiny_dataset, tmp_path / "run", rerun="file.rrd")


def test_a_negative_alpha_is_refused_before_any_work(tiny_dataset, tmp_path):
    with pytest.raises(ValueError, match="--alpha must be >= 0"):
        args(tiny_dataset, tmp_path / "run", alpha=-1.0)
    assert not (tmp_path / "run").exists()


TOWER = ModelConfig(image_encoder="efficientnet-lite0", text_encoder="hashed", text_dim=16, width=32,
                    heads=2)  # fmt: skip


def test_a_tower_trains_on_cached_features(dataset_copy, tmp_path):
    summary = main(args(dataset_copy, tmp_path / "run", model=TOWER))
    last = summary["history"][-1]
    assert last["loss"] > 0 and last["failure_rise"] >= 0
    caches = list((dataset_copy / "features").iterdir())
    assert len(caches) == 1 and caches[0].name.startswith("efficientnet-lite0-32px-cut0-v1-")
    config = checkpoint.read_config(tmp_path / "run" / "best")
    assert config.tower["name"] == "efficientnet-lite0"
    model, _ = checkpoint.load(tmp_path / "run" / "best")  # serves from frames, as the server will
    videos, captions = model.fake_batch(1)
    assert model(videos, captions).shape == (1, 12)
    # Resuming re-reads the cache (nothing recomputed) and gives the same weights as a straight run.
    main(args(dataset_copy, tmp_path / "split", model=TOWER, stop_at=2))
    main(args(dataset_copy, tmp_path / "split", model=TOWER))
    main(args(dataset_copy, tmp_path / "straight", model=TOWER))
    a, b = weights(tmp_path / "straight" / "last"), weights(tmp_path / "split" / "last")
    for key in a:
        torch.testing.assert_close(a[key], b[key], msg=key)


def test_tuned_tower_blocks_train_at_their_own_learning_rate(tiny_dataset, tmp_path):
    model = dataclasses.replace(TOWER, tower_tune_blocks=1)
    critic = Critic(model)
    groups = param_groups(critic)
    assert [g["lr_scale"] for g in groups] == [1.0, 0.1]
    assert sum(len(g["params"]) for g in groups) == len(list(critic.parameters()))
    tuned = {id(p) for p in [*critic.tower.top_blocks.parameters(), *critic.tower.top_head.parameters()]}
    assert {id(p) for p in groups[1]["params"]} == tuned  # the new projection stays at the full rate
    assert [g["lr_scale"] for g in param_groups(Critic(TOWER))] == [1.0]
    optimizer = optimizer_for(critic, 5e-4, 0.01)  # the one optimizer of vlc-train, vlc-loop and the bench
    assert [g["lr"] for g in optimizer.param_groups] == [5e-4, 5e-4 * 0.1]
    assert [g["weight_decay"] for g in optimizer.param_groups] == [0.01, 0.01]
    scale_lr(optimizer, 5e-4, 0.5)  # a step of the schedule: the groups keep their ratio
    assert [g["lr"] for g in optimizer.param_groups] == [5e-4 * 1.0 * 0.5, 5e-4 * 0.1 * 0.5]


RETIRED = ("--beta", "--gamma", "--rewinds-per-batch", "--paraphrases", "--same-task-failures", "--dense-rank",
           "--feature-noise", "--views", "--tower-lr-scale", "--text-lr-scale", "--positives",
           "--model.input-norm", "--model.tower-grid", "--model.image-size")  # fmt: skip


def test_help_lists_the_recipe_as_defaults_in_at_most_40_options_and_no_retired_flag():
    import re

    exe = pathlib.Path(sys.executable).with_name("vlc-train")
    done = subprocess.run([str(exe), "--help"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    # Each option's line starts with its name (a --no-X negation follows it on that line).
    options = set(re.findall(r"^[│ ]*(?:-h, )?(--[a-z][a-z0-9.-]*)", done.stdout, re.MULTILINE))
    assert "--help" in options and len(options) <= 40, sorted(options)  # --help counted
    assert not options & set(RETIRED), sorted(options & set(RETIRED))
    recipe = Args(data=(pathlib.Path("d"),), out=pathlib.Path("o"))
    assert (recipe.model.image_encoder, recipe.negatives, recipe.steps, recipe.warmup, recipe.eval_every) == (
        "efficientnet-lite0",
        "noisy",
        1200,
        60,
        200,
    )  # models/vlc-mw50/README.md's recipe, as defaults


def test_publish_hands_each_selected_checkpoint_to_a_following_server(tiny_dataset, tmp_path, endpoint, sessions, kit):
    from vlc_client import keys
    from vlc_client.bus import BusConfig
    from vlc_client.proto import Status
    from vlc_service.server import CriticServer
    from vlc_service.streaming import LoadedModel
    from vlc_trainer.publishing import Publishing

    # The server starts on a model of the same shape and render as the data, then follows the bus.
    first = main(args(tiny_dataset, tmp_path / "first", steps=2))
    model, config = checkpoint.load(first["best"])
    server = CriticServer(sessions[0], LoadedModel(model, config.version, config), namespace=kit.NS,
                          server_id="follower", follow_models=True).start()  # fmt: skip
    try:
        kit.wait_for_server(sessions[1], "follower")
        publishing = Publishing(publish=True, namespace=kit.NS, publish_hold_s=3.0,
                                bus=BusConfig(connect=(endpoint,)))  # fmt: skip
        summary = main(args(tiny_dataset, tmp_path / "second", seed=1, publishing=publishing))
        best = checkpoint.read_config(tmp_path / "second" / "best").version
        assert summary["published"] and summary["published"][-1] == best
        (reply,) = [r.ok for r in sessions[1].get(keys.status(kit.NS), timeout=5)]  # swapped while it held
        assert Status.FromString(reply.payload.to_bytes()).model_version == best
    finally:
        server.close()


def test_a_16_frame_window_is_trained_evaluated_and_served_as_16(tiny_dataset, tmp_path, monkeypatch):
    """ModelConfig.max_frames owns the window: clips, validation, evaluation and serving all read it."""
    from vlc_service.streaming import LoadedModel
    from vlc_trainer.clips import BatchSampler, FrameStore
    from vlc_trainer.data import Dataset
    from vlc_trainer.eval import Scorer

    lengths = []
    sample = BatchSampler.sample

    def spy(self):
        batch = sample(self)
        lengths.append(batch.videos.shape[1])
        return batch

    monkeypatch.setattr(BatchSampler, "sample", spy)
    config = dataclasses.replace(ModelConfig.tiny(), max_frames=16)
    main(args(tiny_dataset, tmp_path / "run", steps=2, model=config))
    assert lengths and set(lengths) == {16}  # training clips: 16 frames, not 12
    critic, saved = checkpoint.load(tmp_path / "run" / "best")
    assert critic.config.max_frames == 16
    data = Dataset(tiny_dataset)
    record = next(r for r in data.records if r.success)
    scorer = Scorer(critic, FrameStore([(data, record)]))
    assert len(scorer.indices(record)) == 16
    served = LoadedModel(critic, saved.version, saved).score_video(data.load(record).frames, record.caption)
    np.testing.assert_allclose(served, scorer.per_step(record), rtol=1e-5, atol=1e-5)  # server == evaluator


@pytest.mark.slow  # trains, serves and renders (12 s)
def test_the_render_spec_travels_typed_from_the_data_to_the_actors_camera(tiny_args, tmp_path, endpoint, sessions, kit):
    """datagen's spec -> dataset.json -> vlc-train's checkpoint -> Status.render -> vlc-actor's camera."""
    import mujoco

    from vlc_client.actor.cli import Args as ActorArgs
    from vlc_client.actor.task_env import TaskEnv
    from vlc_client.actor.training import CriticLink
    from vlc_client.bus import BusConfig
    from vlc_client.render_spec import RenderSpec
    from vlc_client.sim.render import FrameRenderer
    from vlc_service.server import CriticServer
    from vlc_service.streaming import LoadedModel
    from vlc_trainer.datagen.cli import main as datagen

    # Not the default camera, not turned, and without multisampling: each must reach the actor.
    spec = RenderSpec(camera="topview", width=32, height=32, multisample=0)
    datagen(tiny_args(tmp_path / "data", camera=spec.camera, multisample=spec.multisample))
    model, config = checkpoint.load(main(args(tmp_path / "data", tmp_path / "run", steps=2))["best"])
    assert config.render == spec
    server = CriticServer(sessions[0], LoadedModel(model, config.version, config), namespace=kit.NS,
                          server_id="typed", follow_models=False).start()  # fmt: skip
    train = TaskEnv("reach-v3", seed=0, max_steps=50)
    try:
        kit.wait_for_server(sessions[1], "typed")
        actor = ActorArgs(task="reach-v3", namespace=kit.NS, bus=BusConfig(connect=(endpoint,)))
        link = CriticLink.open(actor, train, "typed-actor")
        try:
            train.set_scene(0)
            train.env.reset()
            frame = link.camera()  # (32, 32, 3): what the actor sends
            mujoco.mj_forward(train.env.model, train.env.data)
            with FrameRenderer(train.env.model, spec) as renderer:
                np.testing.assert_array_equal(frame, renderer.render(train.env.data))
        finally:
            link.close()
    finally:
        server.close()


def test_the_shipped_models_recipe_is_vlc_trains_defaults_and_make_models_command():
    import re
    import shlex

    import tyro

    root = pathlib.Path(__file__).resolve().parents[2]
    for name in ("vlc-mw50", "vlc-mw40"):
        card = (root / "models" / name / "README.md").read_text()
        (line,) = [x for x in card.splitlines() if x.startswith("vlc-train ")]
        quoted = tyro.cli(Args, args=shlex.split(line)[1:])  # the command that trained the shipped checkpoint
        defaults = Args(data=quoted.data, out=quoted.out, tasks=quoted.tasks, threads=1)
        assert quoted == defaults
    make = re.search(r"^TRAIN_ARGS := (.*)$", (root / "Makefile").read_text(), re.MULTILINE).group(1)
    assert make == "--data $(TRAIN_DATA) --threads 1"  # make model: the data, one thread, nothing else
