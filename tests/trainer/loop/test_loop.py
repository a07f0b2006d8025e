"""The closed loop: a real server publishes its episodes, vlc-loop trains a round, gates it,
publishes it, and the server swaps it in for new episodes (real Zenoh on loopback, the tiny
real dataset, a tiny critic on an EfficientNet-Lite0 tower at 32 px)."""

import json
import threading
import time
import types

import numpy as np
import pytest

from vlc_client import reward_client
from vlc_client.bus import BusConfig
from vlc_client.proto import Reward
from vlc_client.relabel import RelabelInbox
from vlc_client.tasks import caption_of
from vlc_service import checkpoint
from vlc_service.episodes import FinishedEpisode
from vlc_service.model import ModelConfig
from vlc_service.streaming import LoadedModel
from vlc_trainer.loop.main import RoundLog
from vlc_trainer.loop.ring import EpisodeRing, record_of
from vlc_trainer.loop.rounds import ranking
from vlc_trainer.loop_cli import Args
from vlc_trainer.train import Args as TrainArgs
from vlc_trainer.train import main as train

TASKS = "reach-v3,drawer-open-v3"
CAPTION = caption_of("reach-v3")
TOWER = ModelConfig(image_encoder="efficientnet-lite0", text_encoder="hashed", text_dim=16, width=32,
                    heads=2)  # fmt: skip
SPEC = {"tower": "t", "render": {"width": 32, "height": 32}}  # what an episode's features are (stands in for one)


@pytest.fixture(scope="module")
def trained(tiny_tower):
    """(a copy of the tiny dataset with cached features, a tiny tower checkpoint trained on it)."""
    return tiny_tower


def episode(caption, steps, success_at=-1, spec=None, actor="a0", name="e0"):
    frozen = np.zeros((steps, 4), np.float16)
    return FinishedEpisode(actor, name, caption, "vlc-x", frozen, np.arange(steps, dtype=np.float32), success_at,
                           spec or SPEC)  # fmt: skip


def test_the_ring_keeps_the_last_n_of_each_caption_and_refuses_other_features():
    ring = EpisodeRing(2, SPEC)
    for i in range(3):
        ring.add(episode("a", 5, name=f"a{i}"))
    ring.add(episode("b", 5, success_at=2))
    assert ring.add(episode("b", 5, spec={**SPEC, "tower": "other"})) is None
    assert [e.episode.episode_id for e in ring.by_caption["a"]] == ["a1", "a2"]
    assert ring.received == 4 and ring.refused["other features"] == 1
    record = ring.by_caption["b"][0].record
    assert (record.success, record.first_success_step, record.n_frames, record.policy) == (True, 2, 5, "on-policy")
    assert [e.arrival for e in ring.since(2)] == [2, 3]


def test_each_rounds_numbers_go_to_rerun_under_loop(tmp_path):
    from rerun.chunk import RrdReader

    log = RoundLog(tmp_path / "run", f"save:{tmp_path / 'loop.rrd'}")
    log.write({"round": 1, "val_r1": 0.9, "gate_passed": True, "ranking_before": None})
    log.write({"round": 2, "val_r1": 0.8, "gate_passed": False, "ranking_before": 0.5})
    log.close()
    rows = {}
    for chunk in RrdReader(tmp_path / "loop.rrd").stream():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    assert rows["/loop/val_r1"] == 2 and rows["/loop/ranking_before"] == 1 and "/loop/gate_passed" not in rows
    assert len((tmp_path / "run" / "rounds.jsonl").read_text().splitlines()) == 2


def test_ranking_is_the_share_of_same_caption_pairs_a_success_wins():
    eps = [types.SimpleNamespace(record=record_of(episode(c, 3, s), i)) for i, (c, s) in
           enumerate([("a", 1), ("a", -1), ("a", -1), ("b", -1)])]  # fmt: skip
    assert ranking(eps, [1.0, 0.5, 2.0, 9.0]) == 0.5  # a: wins over 0.5, loses to 2.0; b has no pair
    assert ranking(eps[1:], [0.0, 0.0, 0.0]) is None


def loop_args(data, ckpt, out, endpoint, **overrides):
    base = dict(checkpoint=ckpt, data=(data,), out=out, tasks=TASKS, episodes_per_round=2, steps_per_round=2,
                captions_per_batch=2, failures_per_batch=2, on_policy_failures=2, val_fraction=0.3, max_rounds=1,
                max_minutes=2.0, publish_hold_s=5.0, namespace="test", bus=BusConfig(connect=(endpoint,)), progress=False)  # fmt: skip
    return Args(**{**base, **overrides})


def serve_for_the_loop(serve, ckpt):
    """(a server of `ckpt` that publishes its episodes and follows announced models, its config)."""
    model, config = checkpoint.load(ckpt)
    return serve(LoadedModel(model, config.version, config), publish_episodes=True, follow_models=True), config


def wait_until(done, timeout: float) -> None:
    """Poll `done()` every 0.1 s until it holds or `timeout` seconds pass (the caller asserts)."""
    deadline = time.monotonic() + timeout
    while not done() and time.monotonic() < deadline:
        time.sleep(0.1)


def send_episode(actor, name, frames, succeed_from=None):
    for t, frame in enumerate(frames):
        success = succeed_from is not None and t >= succeed_from
        obs = reward_client.observation(actor.actor_id, name, t, frame, CAPTION, last=t == len(frames) - 1,
                                        success=success)  # fmt: skip
        actor.send_raw(obs.SerializeToString())
    return actor.answers(len(frames))


@pytest.mark.slow  # a tiny critic trained, then a real round: about 25 s here
def test_a_round_is_trained_gated_published_and_swapped_in_for_new_episodes(trained, sessions, serve, endpoint,
                                                                             tmp_path, kit):  # fmt: skip
    data, ckpt = trained
    server, config = serve_for_the_loop(serve, ckpt)
    out = tmp_path / "loop"
    from vlc_trainer.loop.main import main

    result = {}
    thread = threading.Thread(target=lambda: result.update(main(loop_args(data, ckpt, out, endpoint))))
    thread.start()
    actor = kit.Actor(sessions[1], "arm-0")
    inbox = RelabelInbox(sessions[1], "test", "arm-0")
    wait_until((out / "rounds.jsonl").exists, 60)  # round 0 (the reference) is written once vlc-loop listens
    time.sleep(0.5)
    frames = kit.frames(10, size=32)
    first = send_episode(actor, "ep-0", frames, succeed_from=6) + send_episode(actor, "ep-1", frames[::-1])
    assert all(isinstance(a, Reward) and a.model_version == config.version for a in first)
    wait_until(lambda: len((out / "rounds.jsonl").read_text().splitlines()) >= 2, 120)
    rounds = [json.loads(line) for line in (out / "rounds.jsonl").read_text().splitlines()]
    assert [r["round"] for r in rounds] == [0, 1]
    one = rounds[1]
    assert one["new_episodes"] == 2 and one["new_successes"] == 1 and one["gate_passed"]
    assert one["served_by"] == {config.version: 2} and one["bus_bytes_per_episode"] > 10 * 1280 * 2
    assert one["version"] and one["version"] != config.version
    wait_until(lambda: server.model_version == one["version"], 30)
    assert server.model_version == one["version"]  # hot-swapped: new episodes get the loop's model
    later = send_episode(actor, "ep-2", frames)
    assert {a.model_version for a in later} == {one["version"]}
    # The relabel: the new critic's scores of both stored episodes, as its server scores the same frames.
    relabels = inbox.drain()
    assert [r.model_version for r in relabels] == [one["version"]] and one["relabelled_episodes"] == 2
    by_episode = {e.episode_id: e for e in relabels[0].episodes}
    assert sorted(by_episode) == ["ep-0", "ep-1"] and by_episode["ep-0"].served_by == config.version
    np.testing.assert_allclose(by_episode["ep-0"].scores, [a.score for a in later], atol=2e-3)  # float16 features
    inbox.close()
    thread.join(timeout=60)  # the loop stops after its --publish-hold-s
    assert result["published"] == [one["version"]]
    from vlc_trainer.data import Dataset

    assert sorted(r.success for r in Dataset(out / "episodes")) == [False, True]  # the ring on disk too
    actor.close()


@pytest.mark.slow  # the same tiny critic and a real round
def test_a_gate_that_fails_publishes_nothing_and_the_next_round_starts_from_the_published_weights(trained, kit):
    import torch

    from vlc_trainer.loop.main import offline_part
    from vlc_trainer.loop.rounds import RoundTrainer
    from vlc_trainer.train import optimizer_for

    data, ckpt = trained
    critic, config = checkpoint.load(ckpt)
    args = loop_args(data, ckpt, ckpt.parent.parent / "gate", "tcp/127.0.0.1:1", lr=0.05)
    rng = np.random.default_rng(0)
    train_args, sampler, store, val, captions = offline_part(args, critic, config, rng)
    optimizer = optimizer_for(critic, args.lr, args.weight_decay)
    trainer = RoundTrainer(critic.train(), optimizer, sampler, store, sampler.by_caption, val, captions, args, rng)
    trainer.reference = {**trainer.reference, "val_r1": 2.0}  # unreachable: every round falls short of it
    width = store.clip(val[0], np.arange(1)).shape[1:]  # one frame's frozen feature
    episodes = []
    for i, success_at in enumerate([3, -1, -1]):
        frozen = np.random.default_rng(i).standard_normal((8, *width)).astype(np.float16)
        done = FinishedEpisode("a0", f"e{i}", CAPTION, "vlc-x", frozen, np.arange(8, dtype=np.float32), success_at,
                               SPEC)  # fmt: skip
        episodes.append(types.SimpleNamespace(record=record_of(done, i), episode=done, arrival=i))
    before = {k: v.clone() for k, v in critic.state_dict().items()}
    entry, _ = trainer.run(episodes, episodes)
    assert not entry["gate_passed"] and entry["reference_val_r1"] == 2.0
    for key, value in critic.state_dict().items():  # the round's weights were dropped
        torch.testing.assert_close(value, before[key], msg=key)


@pytest.mark.slow
def test_the_server_keeps_serving_the_last_published_model_when_vlc_loop_is_killed(trained, sessions, serve, endpoint,
                                                                                   tmp_path, kit):  # fmt: skip
    import signal
    import subprocess
    import sys

    data, ckpt = trained
    server, config = serve_for_the_loop(serve, ckpt)
    out = tmp_path / "loop"
    args = ["--checkpoint", str(ckpt), "--data", str(data), "--out", str(out), "--tasks", TASKS, "--namespace", "test",
            "--connect", endpoint, "--episodes-per-round", "2", "--steps-per-round", "2", "--captions-per-batch", "2",
            "--failures-per-batch", "2", "--val-fraction", "0.3", "--no-progress"]  # fmt: skip
    loop = subprocess.Popen([sys.executable, "-m", "vlc_trainer.loop_cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)  # fmt: skip
    try:
        wait_until(lambda: (out / "rounds.jsonl").exists() or loop.poll() is not None, 120)
        assert (out / "rounds.jsonl").exists(), loop.communicate(timeout=10)[0][-3000:]
        time.sleep(0.5)
        actor = kit.Actor(sessions[1], "arm-0")
        frames = kit.frames(10, size=32)
        send_episode(actor, "ep-0", frames, succeed_from=5)
        send_episode(actor, "ep-1", frames[::-1])
        wait_until(lambda: server.model_version != config.version, 120)
        published = server.model_version
        assert published != config.version, "vlc-loop published nothing"
        loop.send_signal(signal.SIGKILL)  # the trainer dies mid-run, no goodbye
        loop.wait(timeout=30)
        answers = send_episode(actor, "ep-2", frames)  # the server goes on with the last model it took
        assert {a.model_version for a in answers} == {published}
        actor.close()
    finally:
        if loop.poll() is None:
            loop.kill()


@pytest.mark.slow
def test_vlc_bench_rl_runs_a_vlc_loop_run_with_its_own_server_and_trainer(trained, tmp_path):
    import subprocess
    import sys

    data, ckpt = trained
    out = tmp_path / "bench"
    run = subprocess.run(
        [sys.executable, "-m", "vlc_trainer.bench.cli", "rl", "--tasks", "reach-v3", "--rewards", "vlc-loop",
         "--seeds", "1", "--steps", "120", "--learning-starts", "40", "--eval-every", "60", "--eval-episodes", "1",
         "--episode-steps", "20", "--parallel", "1", "--sac.hidden", "32", "32", "--sac.batch-size", "32",
         "--checkpoint", str(ckpt), "--out", str(out), "--loop.data", str(data), "--loop.episodes-per-round", "2",
         "--loop.steps-per-round", "2"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    results = json.loads((out / "results.json").read_text())
    assert (
        len(results["runs"]["reach-v3/vlc-loop"]) == 1
        and results["summary"]["tasks"]["reach-v3"]["rewards"]["vlc-loop"]
    )
    rounds = [json.loads(x) for x in (out / "reach-v3-vlc-loop-0" / "loop" / "rounds.jsonl").read_text().splitlines()]
    assert len(rounds) >= 2 and rounds[1]["new_episodes"] >= 2  # 6 training episodes + evaluations: rounds ran
    assert all(cpu is not None and cpu > 0 for cpu in results["loops_cpu_s"]["reach-v3/vlc-loop/0"])
    # The first round was published, so the actor rewrote the rewards of the episodes it had stored.
    assert rounds[1]["version"] and rounds[1]["relabelled_episodes"] >= 2
    assert results["loop_rounds"]["reach-v3/vlc-loop/0"]["rounds"] == len(rounds) - 1
    relabel = json.loads((out / "reach-v3-vlc-loop-0" / "policy.json").read_text())["relabel"]
    assert relabel["relabels"] >= 1 and relabel["relabelled_transitions"] >= 2 * 19, relabel


def test_the_ring_on_disk_is_a_bounded_dataset_vlc_train_trains_on_with_the_cached_features(trained, tmp_path):
    import torch

    from vlc_service.model.feature_spec import feature_spec
    from vlc_trainer.data import Dataset, DatasetError
    from vlc_trainer.loop.archive import EpisodeArchive

    data, ckpt = trained
    critic, config = checkpoint.load(ckpt)
    spec = feature_spec(critic, config.render)
    ring = EpisodeRing(2, spec)
    archive = EpisodeArchive(tmp_path / "episodes", config.render, ring.spec, per_caption=2)
    width = critic.encode_frozen(torch.zeros(1, 32, 32, 3, dtype=torch.uint8)).shape[1:]  # one frame's feature
    for i, success_at in enumerate([-1, 4, -1]):
        frozen = np.random.default_rng(i).standard_normal((9, *width)).astype(np.float16)
        done = FinishedEpisode("a0", f"e{i}", CAPTION, "vlc-x", frozen, np.arange(9, dtype=np.float32), success_at,
                               spec)  # fmt: skip
        archive.add(ring.add(done))
    on_disk = Dataset(tmp_path / "episodes")
    assert [r.id for r in on_disk] == ["reach-v3/on-policy-000001", "reach-v3/on-policy-000002"]  # the bound
    assert (
        len(list((tmp_path / "episodes").rglob("*.npy"))) == 2
        and len(list((tmp_path / "episodes").rglob("*.npz"))) == 2
    )
    with pytest.raises(DatasetError, match="holds no frames"):
        on_disk.load(on_disk.records[0])
    run = TrainArgs(data=(data, tmp_path / "episodes"), out=tmp_path / "train", tasks=TASKS, steps=2,
                    captions_per_batch=2, failures_per_batch=2, eval_every=2, val_fraction=0.3, model=TOWER,
                    negatives="all", progress=False)  # fmt: skip
    result = train(run)  # reads the archive's cached features: it would fail on the frames it lacks
    assert result["steps"] == 2
