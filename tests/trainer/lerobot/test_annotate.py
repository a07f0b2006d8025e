"""vlc-score annotating a whole LeRobot dataset (LeRobot-written, Meta-World episodes) with a tiny critic."""

import json
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch

from vlc_service import checkpoint
from vlc_service.model import Critic, ModelConfig
from vlc_trainer.lerobot.dataset import LeRobotDataset
from vlc_trainer.score.cli import Args, main
from vlc_trainer.score.critics import LocalCritic
from vlc_trainer.score.fit import fit_frames

FIXTURE = pathlib.Path(__file__).parent / "data" / "metaworld-v30"


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    torch.manual_seed(0)
    directory = tmp_path_factory.mktemp("ckpt") / "tiny"
    checkpoint.save(directory, Critic(ModelConfig.tiny()), extra={"render": {"width": 32, "height": 32}})
    return directory


@pytest.fixture
def dataset(tmp_path):
    return shutil.copytree(FIXTURE, tmp_path / "metaworld-v30")


def test_every_frame_gets_the_score_of_scoring_its_episode_directly(dataset, tiny):
    summary = main(Args(video=dataset, checkpoint=tiny, progress=False))
    out = pathlib.Path(summary["out"])
    assert out == dataset / "vlc" / summary["model_version"] / "observation.images.corner"  # per model and camera
    assert summary["scored_now"] == 4 and summary["frames"] == 278
    rewards = pq.read_table(out / "rewards.parquet").to_pydict()
    assert list(rewards) == ["index", "episode_index", "frame_index", "timestamp", "vlc.score", "vlc.reward"]
    assert rewards["index"] == list(range(278))  # joins onto LeRobot's own frames by `index`
    data, critic = LeRobotDataset(dataset), LocalCritic(tiny)
    for episode in data:
        rows = [i for i, e in enumerate(rewards["episode_index"]) if e == episode.index]
        assert [rewards["frame_index"][i] for i in rows] == list(range(episode.length))
        frames, _ = fit_frames(data.frames(episode, "observation.images.corner"), 32, 32)
        direct = critic.score(frames, episode.task)  # (T,): the same decoded frames scored directly
        np.testing.assert_allclose([rewards["vlc.score"][i] for i in rows], direct, atol=1e-6)
        np.testing.assert_allclose([rewards["vlc.reward"][i] for i in rows], direct - direct[0], atol=1e-6)
    assert set(summary["tasks"]) == {"Open a drawer", "Press a button"}
    for row in summary["tasks"].values():  # one success and one failure of each task
        assert row["successes"]["episodes"] == row["failures"]["episodes"] == 1
        assert row["p_success_above_failure"] in (0.0, 1.0)
    assert json.loads((out / "summary.json").read_text()) == summary


def test_a_stopped_annotation_resumes_where_it_stopped(dataset, tiny):
    first = main(Args(video=dataset, checkpoint=tiny, progress=False))
    out = pathlib.Path(first["out"])
    whole = pq.read_table(out / "rewards.parquet")
    (out / "episode-000002.parquet").unlink()  # as if stopped before episode 2 was written
    (out / "rewards.parquet").unlink()
    again = main(Args(video=dataset, checkpoint=tiny, progress=False))
    assert again["scored_now"] == 1 and again["tasks"] == first["tasks"]
    assert pq.read_table(out / "rewards.parquet").equals(whole)


def test_bad_requests_are_refused_before_any_work(dataset, tiny):
    with pytest.raises(ValueError, match="scored for each episode's own task"):
        main(Args(video=dataset, checkpoint=tiny, caption=("open the drawer",)))
    with pytest.raises(ValueError, match="has no camera 'observation.images.top'"):
        main(Args(video=dataset, checkpoint=tiny, camera="observation.images.top"))
    assert not (dataset / "vlc").exists()


def test_the_command_annotates_and_prints_its_summary(dataset, tiny):
    done = subprocess.run([sys.executable, "-m", "vlc_trainer.score.cli", str(dataset), "--checkpoint", str(tiny),
                           "--no-progress"], capture_output=True, text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "| Open a drawer | 1, " in done.stdout and "4 episodes (4 scored now), 278 frames" in done.stdout


@pytest.mark.slow  # a real server on the bus
def test_through_a_running_server_the_annotation_is_the_in_process_one(dataset, tiny, tmp_path, serve, kit, endpoint):
    from vlc_service.streaming import LoadedModel

    local = main(Args(video=dataset, checkpoint=tiny, progress=False))
    whole = pq.read_table(pathlib.Path(local["out"]) / "rewards.parquet")
    shutil.rmtree(dataset / "vlc")
    model, config = checkpoint.load(tiny)
    serve(LoadedModel(model, config.version, config), namespace=kit.NS)
    served = main(Args(video=dataset, connect=endpoint, namespace=kit.NS, progress=False))
    assert served["out"] == local["out"] and set(served["tasks"]) == set(local["tasks"])
    again = pq.read_table(pathlib.Path(served["out"]) / "rewards.parquet").to_pydict()
    np.testing.assert_allclose(again["vlc.score"], whole.to_pydict()["vlc.score"], atol=1e-5)
