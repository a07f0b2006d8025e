"""vlc-score on a real mp4 of rendered Meta-World frames: in process, as a subprocess, and through a real server."""

import json
import os
import subprocess
import sys

import imageio.v3 as iio
import numpy as np
import pytest
import torch

from vlc_service import checkpoint
from vlc_service.model import Critic, ModelConfig
from vlc_service.streaming import LoadedModel
from vlc_trainer.score.cli import Args, main

CAPTION = "open the drawer"


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    """An mp4 of 24 rendered drawer-open frames at 64x64, from an expert, so the picture changes."""
    from metaworld.policies import ENV_POLICY_MAP

    from vlc_client.sim.env import make_env
    from vlc_client.sim.render import FrameRenderer, RenderSpec

    env = make_env("drawer-open-v3")
    obs, _ = env.reset(seed=0)
    expert, frames = ENV_POLICY_MAP["drawer-open-v3"](), []
    with FrameRenderer(env.unwrapped.model, RenderSpec(width=64, height=64)) as renderer:
        for _ in range(24):
            frames.append(renderer.render(env.unwrapped.data))
            for _ in range(4):
                obs, *_ = env.step(np.clip(expert.get_action(obs), -1, 1))
    path = tmp_path_factory.mktemp("clip") / "drawer.mp4"
    iio.imwrite(path, np.stack(frames), plugin="pyav", codec="libx264", fps=10)
    return path


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    torch.manual_seed(0)
    directory = tmp_path_factory.mktemp("ckpt") / "tiny"
    checkpoint.save(
        directory, Critic(ModelConfig.tiny()), extra={"render": {"camera": "corner", "width": 32, "height": 32}}
    )
    return directory


def run_cli(*argv):
    env = {**os.environ, "MUJOCO_GL": "egl"}
    return subprocess.run([sys.executable, "-m", "vlc_trainer.score.cli", *map(str, argv)], capture_output=True,
                          text=True, timeout=300, env=env)  # fmt: skip


@pytest.mark.slow  # a vlc-server/vlc-record process: 6-8 s, kept out of the 5-minute quick tier
def test_the_same_scores_in_process_as_a_subprocess_and_through_a_real_server(
    clip, tiny, tmp_path, serve, kit, endpoint
):
    done = run_cli(clip, "--caption", CAPTION, "--checkpoint", tiny, "--json-out", tmp_path / "local.json")
    assert done.returncode == 0, done.stderr
    assert "| step | score | reward |" in done.stdout and "24 frames" in done.stdout
    local = json.loads((tmp_path / "local.json").read_text())["captions"][CAPTION]

    model, config = checkpoint.load(tiny)
    serve(LoadedModel(model, config.version, config), namespace=kit.NS)
    served = main(Args(video=clip, caption=(CAPTION,), connect=endpoint, namespace=kit.NS))["captions"][CAPTION]
    assert len(served["scores"]) == 24 and np.ptp(served["scores"]) > 0  # the critic saw the drawer move
    np.testing.assert_allclose(served["scores"], local["scores"], atol=1e-5)
    assert served["rewards"][0] == 0.0 and served["rewards"] == pytest.approx(
        [s - served["scores"][0] for s in served["scores"]], abs=1e-6)  # fmt: skip


def test_several_captions_are_ranked_and_the_plot_and_recording_are_written(clip, tiny, tmp_path, capsys):
    out = main(Args(video=clip, caption=(CAPTION, "close the drawer"), checkpoint=tiny, plot=tmp_path / "s.png",
                    rerun=tmp_path / "s.rrd"))  # fmt: skip
    text = capsys.readouterr().out
    assert set(out["captions"]) == {CAPTION, "close the drawer"} and "the critic believes:" in text
    assert (tmp_path / "s.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and (tmp_path / "s.rrd").stat().st_size > 1000


def test_a_corrupt_file_a_missing_caption_and_a_missing_file_get_clear_errors(clip, tiny, tmp_path):
    corrupt = tmp_path / "broken.mp4"
    corrupt.write_bytes(clip.read_bytes()[:200] + os.urandom(2000))  # a header, then garbage
    done = run_cli(corrupt, "--caption", CAPTION, "--checkpoint", tiny)
    assert done.returncode == 2 and "vlc-score: error: cannot decode" in done.stderr and "Traceback" not in done.stderr
    done = run_cli(clip, "--checkpoint", tiny)
    assert done.returncode == 2 and "no caption" in done.stderr
    done = run_cli(tmp_path / "nothing.mp4", "--caption", CAPTION)
    assert done.returncode == 2 and "does not exist" in done.stderr


def test_no_server_is_a_clear_error(clip, endpoint):
    done = run_cli(clip, "--caption", CAPTION, "--connect", endpoint, "--timeout-s", "2")
    assert done.returncode == 2 and "no vlc-server answered" in done.stderr


def test_a_vlc_datagen_dataset_is_annotated_whole_and_a_rerun_resumes(tiny_tower, tmp_path, capsys):
    import shutil

    data, start = tiny_tower
    copy = tmp_path / "data"
    shutil.copytree(data, copy)
    summary = main(Args(video=copy, checkpoint=start, progress=False))
    version = checkpoint.read_config(start).version
    out = copy / "vlc" / version
    rows = [json.loads(line) for line in (out / "scores.jsonl").read_text().splitlines()]
    manifest = [json.loads(line) for line in (copy / "manifest.jsonl").read_text().splitlines()]
    assert summary["episodes"] == len(rows) == len(manifest) and summary["scored_now"] == len(rows)
    assert {r["id"] for r in rows} == {m["id"] for m in manifest}
    for row in rows:
        assert len(row["scores"]) == len(row["rewards"]) == len(row["frame_steps"]) and row["rewards"][0] == 0.0
    assert set(summary["tasks"]) == {m["task"] for m in manifest}
    assert json.loads((out / "summary.json").read_text())["tasks"] == summary["tasks"]
    assert "| task |" in capsys.readouterr().out
    # a stop mid-write: the torn line's episode is scored again, the others are kept
    (out / "scores.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows[:-1]) + '{"id": "torn')
    again = main(Args(video=copy, checkpoint=start, progress=False))
    assert again["scored_now"] == 1 and again["tasks"] == summary["tasks"]
    assert len((out / "scores.jsonl").read_text().splitlines()) == len(rows)
    with pytest.raises(ValueError, match="own caption"):
        main(Args(video=copy, checkpoint=start, caption=("open the drawer",)))
