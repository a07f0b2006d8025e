"""vlc-record: episodes streamed on a real bus become a dataset that vlc-train reads; cut-off
episodes are marked and left out, late-joined ones are not recorded."""

import dataclasses
import json
import pathlib
import time

import numpy as np
import pytest

from vlc_client import codec
from vlc_client.proto import Observation
from vlc_client.render_spec import RenderSpec
from vlc_service.model import ModelConfig
from vlc_trainer import record, train
from vlc_trainer.data import Dataset

RENDER = {"camera": "corner", "width": 32, "height": 32}
CAPTION = "Open a drawer"  # drawer-open-v3


def obs(actor, episode, step, frame, caption=CAPTION, last=False, success=None):
    o = Observation(actor_id=actor, episode_id=episode, step=step, caption=caption, image=codec.encode_rgb8(frame),
                    last=last)  # fmt: skip
    if success is not None:
        o.success = success
    return o


def frames(n, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (n, 32, 32, 3), dtype=np.uint8)


def assembler(**kw):
    return record.EpisodeAssembler(RENDER, kw.get("max_open", 4), kw.get("max_steps", 50), kw.get("timeout", 5.0))


def test_a_complete_episode_comes_out_whole():
    a, video = assembler(), frames(4)
    done = [a.feed(obs("x", "e", t, video[t], last=t == 3, success=t == 3), 0.0) for t in range(4)]
    assert done[:3] == [[], [], []]
    ((episode, why),) = done[3]
    assert why == "" and len(episode.frames) == 4 and episode.success == [False, False, False, True]
    np.testing.assert_array_equal(np.stack(episode.frames), video)


@pytest.mark.parametrize(
    "second, reason",
    [
        (lambda v: obs("x", "e", 2, v[2]), "step 2 after step 0"),
        (lambda v: obs("x", "e", 0, v[0]), "step 0 after step 0"),
        (lambda v: obs("x", "e", 1, v[1], caption="Reach a goal position"), "caption changed"),
        (lambda v: obs("x", "e", 1, frames(1)[0][:16]), "16x32 frame"),
    ],
)
def test_an_episode_that_breaks_is_cut_where_it_broke(second, reason):
    a, video = assembler(), frames(4)
    a.feed(obs("x", "e", 0, video[0]), 0.0)
    ((episode, why),) = a.feed(second(video), 0.0)
    assert reason in why and len(episode.frames) == 1
    assert a.feed(obs("x", "e", 3, video[3], last=True), 0.0) == []  # the rest is not recorded either


def test_late_joins_capacity_timeouts_and_shutdown():
    a, video = assembler(max_open=1, timeout=5.0), frames(3)
    assert a.feed(obs("x", "late", 5, video[0]), 0.0) == [] and a.counts.joined_late == 1
    assert a.feed(obs("x", "late", 6, video[1], last=True), 0.0) == []
    a.feed(obs("x", "one", 0, video[0]), 0.0)
    assert a.feed(obs("y", "two", 0, video[0]), 0.0) == [] and a.counts.over_capacity == 1
    assert a.expire(1.0) == []
    ((episode, why),) = a.expire(10.0)
    assert episode.episode_id == "one" and "no step for 5 s" in why
    a.feed(obs("z", "three", 0, video[0]), 10.0)
    ((episode, why),) = a.close()
    assert episode.episode_id == "three" and "still open" in why


def test_records_a_bus_stream_that_vlc_train_then_reads(tiny_dataset, tmp_path, sessions, kit):
    render = json.loads((tiny_dataset / "dataset.json").read_text())["render"]
    args = record.Args(out=tmp_path / "rec", namespace=kit.NS, render=json.dumps(render), episode_timeout_s=30)
    recorder = record.Recorder(sessions[0], args, render).start()
    actor = kit.Actor(sessions[1], "rl-actor")
    video = frames(8, seed=3)
    for t in range(6):  # a complete failure
        actor.send_raw(obs("rl-actor", "done", t, video[t], last=t == 5, success=False).SerializeToString())
    for t in range(3):  # a success, then a gap: cut
        actor.send_raw(obs("rl-actor", "gap", t, video[t], success=True).SerializeToString())
    actor.send_raw(obs("rl-actor", "gap", 4, video[4], success=True).SerializeToString())
    for t in range(3, 6):  # joined late: never recorded
        actor.send_raw(obs("rl-actor", "late", t, video[t]).SerializeToString())
    deadline = time.monotonic() + 10
    while recorder.counts.recorded + recorder.counts.cut < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    counts = recorder.close()
    actor.close()
    assert (counts.recorded, counts.cut, counts.joined_late) == (1, 1, 1)

    data = Dataset(tmp_path / "rec")
    done, gap = data["drawer-open-v3/bus-0"], data["drawer-open-v3/bus-1"]
    assert (done.cut, done.success, done.length, done.source) == (False, False, 5, f"vlc/{kit.NS}/rl-actor/done")
    assert (gap.cut, gap.n_frames, gap.first_success_step) == (True, 3, 0)
    episode = data.load(done, verify=True)
    np.testing.assert_array_equal(episode.frames, video[:6])
    assert np.isnan(episode.actions).all()  # not on the bus, and says so

    summary = train.main(train.Args(data=(tiny_dataset, tmp_path / "rec"), out=tmp_path / "train",
                                    tasks="reach-v3,drawer-open-v3", steps=2, captions_per_batch=2,
                                    failures_per_batch=2, eval_every=2, val_fraction=0.3, model=ModelConfig.tiny(),
                                    progress=False))  # fmt: skip
    assert summary["history"][-1]["step"] == 2


@pytest.mark.slow  # a vlc-server/vlc-record process: 6-8 s, kept out of the 5-minute quick tier
def test_the_cli_records_until_its_duration_and_reports(tmp_path, endpoint, sessions, kit):
    import subprocess
    import sys

    argv = [sys.executable, "-m", "vlc_trainer.record", "--out", str(tmp_path / "rec"), "--namespace", kit.NS,
            "--render", json.dumps(RENDER), "--connect", endpoint, "--duration-s", "4"]  # fmt: skip
    process = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert "vlc-record: recording" in process.stdout.readline()
    time.sleep(0.5)
    actor = kit.Actor(sessions[1], "cli-actor")
    video = frames(3)
    for t in range(3):
        actor.send_raw(obs("cli-actor", "e", t, video[t], last=t == 2).SerializeToString())
    out, err = process.communicate(timeout=60)
    actor.close()
    assert process.returncode == 0, err
    assert "1 recorded, 0 cut" in out
    assert len(Dataset(tmp_path / "rec")) == 1
    bad = subprocess.run(argv[:-2] + ["--max-episode-steps", "1"], capture_output=True, text=True)
    assert bad.returncode == 2 and "--max-episode-steps must be >= 2" in bad.stderr


def test_the_render_spec_comes_from_the_servers_status_unless_given(sessions, serve, kit):
    args = record.Args(out=pathlib.Path("unused"), namespace=kit.NS)
    with pytest.raises(ValueError, match="no vlc-server answered on namespace 'test'"):
        record.render_of(sessions[1], args)
    model = kit.tiny_model()
    model.config = model.config.replace(render=RenderSpec.from_dict(RENDER))
    serve(model)
    assert record.render_of(sessions[1], args) == RenderSpec.from_dict(RENDER).to_dict()  # typed, whole
    given = {"camera": "corner", "width": 24, "height": 24}
    assert (
        record.render_of(sessions[1], dataclasses.replace(args, render=json.dumps(given)))
        == RenderSpec(width=24, height=24).to_dict()
    )
    with pytest.raises(ValueError, match="unknown camera"):
        record.render_of(sessions[1], dataclasses.replace(args, render='{"camera": "up", "width": 8, "height": 8}'))
