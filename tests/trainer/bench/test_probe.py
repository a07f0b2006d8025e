"""`vlc-bench probe` replays real vlc-actor policies in real Meta-World and scores them with a critic."""

import json

import numpy as np
import pytest
import torch

from vlc_client.actor.cli import Args, main
from vlc_service import checkpoint
from vlc_service.model import Critic, ModelConfig
from vlc_trainer.bench.probe import ProbeBench, load_policy, run
from vlc_trainer.bench.rl import RLBench, report


@pytest.fixture(scope="module")
def rl_out(tmp_path_factory):
    """A tiny `vlc-bench rl` output: one dense run of reach-v3, seed 0, and a tiny 32 px critic."""
    out = tmp_path_factory.mktemp("rl")
    main(Args(task="reach-v3", reward="dense", seed=0, total_steps=60, learning_starts=30, max_episode_steps=20,
              eval_every=0, eval_episodes=1, out=out / "reach-v3-dense-0", sac=_tiny_sac()))  # fmt: skip
    torch.manual_seed(0)
    checkpoint.save(out / "critic", Critic(ModelConfig.tiny()), extra={"render": {"width": 32, "height": 32}})
    bench = RLBench(tasks=("reach-v3",), rewards=("dense",), seeds=1, steps=60, episode_steps=12,
                    checkpoint=out / "critic", out=out, report_only=True)  # fmt: skip
    report(bench, failed=[], wall_s=None)  # results.json: what the probe reads the critic and episode length from
    return out


def _tiny_sac():
    from vlc_client.actor.sac import SACConfig

    return SACConfig(hidden=(32, 32), batch_size=16)


def test_a_loaded_policy_acts_as_the_saved_one(rl_out):
    from safetensors.torch import load_file

    from vlc_client.sim.env import bare_env

    env = bare_env("reach-v3")
    agent = load_policy(rl_out / "reach-v3-dense-0", env)
    tensors = load_file(str(rl_out / "reach-v3-dense-0" / "policy.safetensors"))
    obs = np.random.default_rng(0).normal(size=(5, env.observation_space.shape[0])).astype(np.float32)
    with torch.no_grad():
        mean, _ = agent.actor(torch.from_numpy(obs))  # (5, A)
        trunk = torch.from_numpy(obs)
        for i in (0, 2):  # Linear, ReLU, Linear, ReLU: the saved weights by hand
            trunk = torch.relu(trunk @ tensors[f"actor.trunk.{i}.weight"].T + tensors[f"actor.trunk.{i}.bias"])
        expected = trunk @ tensors["actor.mean.weight"].T + tensors["actor.mean.bias"]  # (5, A)
    torch.testing.assert_close(mean, expected)


@pytest.mark.slow
def test_the_probe_scores_every_step_of_each_policys_episodes(rl_out, capsys):
    bench = ProbeBench(runs=rl_out, tasks=("reach-v3",), policies=("random", "dense"), episodes=2,
                       out=rl_out / "probe", filmstrip_steps=(0, 6, 12, 50))  # fmt: skip
    probe = run(bench)["tasks"]["reach-v3"]
    for policy in ("random", "dense"):
        row = probe["policies"][policy]
        assert len(row["episodes"]) == 2 and row["success"] == 0.0  # 12 steps: reach is not reached
        for episode in row["episodes"]:
            assert len(episode["vlc_reward"]) == len(episode["dense_reward"]) == 12
            assert episode["vlc_return"] == pytest.approx(sum(episode["vlc_reward"]), abs=1e-3)
            assert episode["dense_return"] == pytest.approx(sum(episode["dense_reward"]), abs=1e-3)
    # The two policies act differently, so the critic sees different videos.
    assert (
        probe["policies"]["random"]["episodes"][0]["vlc_reward"]
        != probe["policies"]["dense"]["episodes"][0]["vlc_reward"]
    )
    assert probe["success_auc"] is None and probe["successes"] == 0  # no successes: no AUC, and no NaN in the JSON
    saved = json.loads((rl_out / "probe.json").read_text())
    assert saved["tasks"]["reach-v3"]["policies"]["dense"]["vlc_return"] == probe["policies"]["dense"]["vlc_return"]
    assert (rl_out / "probe.png").stat().st_size > 0
    assert "| reach-v3 (critic) | dense | 0% |" in capsys.readouterr().out
    again = run(bench)["tasks"]["reach-v3"]  # the same scenes, policies and draws: the same numbers
    assert again["policies"]["dense"]["vlc_return"] == probe["policies"]["dense"]["vlc_return"]
    assert again["policies"]["random"]["vlc_return"] == probe["policies"]["random"]["vlc_return"]


def test_a_policy_that_was_never_trained_is_named(rl_out):
    with pytest.raises(ValueError, match="reach-v3-vlc-0"):
        ProbeBench(runs=rl_out, tasks=("reach-v3",), policies=("dense", "vlc"))
    with pytest.raises(ValueError, match="not a vlc-bench rl output"):
        ProbeBench(runs=rl_out / "critic", tasks=("reach-v3",), policies=("random",))
