"""`vlc-bench probe` replays real vlc-actor policies in real Meta-World and scores them with a critic."""

import json
import math

import numpy as np
import pytest
import torch

from vlc_client.actor.cli import Args, main
from vlc_client.reward_env import ReturnScaler
from vlc_service import checkpoint
from vlc_service.model import Critic, ModelConfig
from vlc_trainer.bench.probe import ProbeBench, held, load_policy, over_seeds, return_scale, run
from vlc_trainer.bench.rl import RLBench, report


@pytest.fixture(scope="module")
def rl_out(tmp_path_factory):
    """A tiny `vlc-bench rl` output: dense runs of reach-v3, seeds 0 and 1, and a tiny 32 px critic."""
    out = tmp_path_factory.mktemp("rl")
    for seed in (0, 1):
        main(Args(task="reach-v3", reward="dense", seed=seed, total_steps=60, learning_starts=30, max_episode_steps=20,
                  eval_every=0, eval_episodes=1, out=out / f"reach-v3-dense-{seed}", sac=_tiny_sac()))  # fmt: skip
    torch.manual_seed(0)
    checkpoint.save(out / "critic", Critic(ModelConfig.tiny()), extra={"render": {"width": 32, "height": 32}})
    bench = RLBench(tasks=("reach-v3",), rewards=("dense",), seeds=2, steps=60, episode_steps=12,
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
    bench = ProbeBench(runs=rl_out, tasks=("reach-v3",), policies=("random", "dense", "expert"), episodes=2, seeds=2,
                       out=rl_out / "probe", filmstrip_steps=(0, 6, 12, 50))  # fmt: skip
    task = run(bench)["tasks"]["reach-v3"]
    assert sorted(task["seeds"]) == ["0", "1"]
    probe = task["seeds"]["0"]
    for one in task["seeds"].values():
        for policy in ("random", "dense"):
            row = one["policies"][policy]
            assert len(row["episodes"]) == 2 and row["success"] == 0.0  # 12 steps: reach is not reached
            assert row["success_held"] is None and all(e["success_held"] is None for e in row["episodes"])
            for episode in row["episodes"]:
                assert len(episode["vlc_reward"]) == len(episode["dense_reward"]) == 12
                assert episode["vlc_return"] == pytest.approx(sum(episode["vlc_reward"]), abs=1e-3)
                assert episode["dense_return"] == pytest.approx(sum(episode["dense_reward"]), abs=1e-3)
        for row in one["policies"].values():  # the held return holds from each episode's first success, if any
            for episode in row["episodes"]:
                kept = held(np.asarray(episode["vlc_reward"]), episode["first_success"])
                assert episode["vlc_return_held"] == pytest.approx(kept.sum(), abs=1e-3)
            assert row["return_scale"] == [return_scale(row["episodes"], 0.99, hold) for hold in (False, True)]
    assert (
        probe["policies"]["expert"]["episodes"][0]["dense_return"]
        > probe["policies"]["random"]["episodes"][0]["dense_return"]
    )
    # The two policies act differently, so the critic sees different videos; so do the two seeds' policies and scenes.
    assert (
        probe["policies"]["random"]["episodes"][0]["vlc_reward"]
        != probe["policies"]["dense"]["episodes"][0]["vlc_reward"]
    )
    assert (
        task["seeds"]["1"]["policies"]["dense"]["episodes"][0]["dense_reward"]
        != probe["policies"]["dense"]["episodes"][0]["dense_reward"]
    )
    assert probe["success_auc"] is None and probe["successes"] == 0  # no successes: no AUC, and no NaN in the JSON
    over = task["over_seeds"]
    assert (
        over["success_auc"] is None
        and over["episodes"] == 8  # random and dense: the expert is not pooled
        and over["policies"]["dense"]["success"] == [0.0, 0.0, 0.0]
    )
    seed_means = [task["seeds"][s]["policies"]["dense"]["vlc_return"][0] for s in ("0", "1")]
    assert over["policies"]["dense"]["vlc_return"][0] == pytest.approx(np.mean(seed_means), abs=1e-3)
    saved = json.loads((rl_out / "probe.json").read_text())
    assert (
        saved["tasks"]["reach-v3"]["seeds"]["0"]["policies"]["dense"]["vlc_return"]
        == probe["policies"]["dense"]["vlc_return"]
    )
    assert (rl_out / "probe.png").stat().st_size > 0
    printed = capsys.readouterr().out
    assert "| reach-v3 (critic) | 1 | dense | 0% |" in printed and "| reach-v3 | dense | 0% [0%, 0%] |" in printed
    again = run(bench)["tasks"]["reach-v3"]["seeds"]["0"]  # the same scenes, policies and draws: the same numbers
    assert again["policies"]["dense"]["vlc_return"] == probe["policies"]["dense"]["vlc_return"]
    assert again["policies"]["random"]["vlc_return"] == probe["policies"]["random"]["vlc_return"]


def test_resume_keeps_the_seeds_probed_and_probes_the_others(rl_out, capsys):
    settings = dict(runs=rl_out, tasks=("reach-v3",), policies=("random", "dense"), episodes=1,
                    out=rl_out / "probe-resumed", filmstrip_steps=())  # fmt: skip
    first = run(ProbeBench(**settings, seed=0))["tasks"]["reach-v3"]
    both = run(ProbeBench(**settings, seed=0, seeds=2, resume=True))["tasks"]["reach-v3"]
    assert "kept reach-v3, seed 0 (--resume)" in capsys.readouterr().out
    assert sorted(both["seeds"]) == ["0", "1"] and both["seeds"]["0"] == first["seeds"]["0"]  # seed 0 kept as probed
    assert both["over_seeds"]["seeds"] == [0, 1]
    saved = json.loads((rl_out / "probe-resumed.json").read_text())
    assert sorted(saved["tasks"]["reach-v3"]["seeds"]) == ["0", "1"]
    assert not list(rl_out.glob(".probe-resumed.json.tmp-*"))  # written beside, then renamed over
    # the kept seeds must have been probed as asked now
    with pytest.raises(ValueError, match="probed with other policies, episodes than asked"):
        ProbeBench(**{**settings, "episodes": 2, "policies": ("random",)}, resume=True)
    (rl_out / "broken.json").write_text("{")
    with pytest.raises(ValueError, match="not a vlc-bench probe output"):
        ProbeBench(**{**settings, "out": rl_out / "broken"}, resume=True)


def _seed_probe(successes: list[bool], returns: list[float]) -> dict:
    """One seed's probe of one policy, as probe_task writes it (only what over_seeds reads)."""
    episodes = [
        {"success": w, "vlc_return": r, "vlc_return_held": r + 1.0} for w, r in zip(successes, returns, strict=True)
    ]
    row = {"success": float(np.mean(successes)), "dense_return": [1.0, 0.0], "vlc_return": [float(np.mean(returns)), 0.0],
           "vlc_return_held": [float(np.mean(returns)) + 1.0, 0.0], "alignment": [None, None],
           "return_scale": [len(returns), 2.0 * len(returns)], "episodes": episodes}  # fmt: skip
    wins = [r for w, r in zip(successes, returns, strict=True) if w]
    losses = [r for w, r in zip(successes, returns, strict=True) if not w]
    auc = None if not wins or not losses else float(np.mean([w > x for w in wins for x in losses]))
    return {"policies": {"vlc": row}, "success_auc": auc, "success_auc_held": auc, "successes": sum(successes),
            "episodes": len(successes)}  # fmt: skip


def test_over_seeds_takes_each_seed_as_one_value():
    probes = {0: _seed_probe([True, False], [2.0, 1.0]), 1: _seed_probe([True, True], [0.0, 0.0]),
              2: _seed_probe([False, True], [3.0, 1.0])}  # fmt: skip
    over = over_seeds(probes)
    success, low, high = over["policies"]["vlc"]["success"]
    assert success == pytest.approx(2 / 3, abs=1e-4) and 0.0 <= low < success < high <= 1.0
    vlc = over["policies"]["vlc"]["vlc_return"]
    assert vlc[0] == pytest.approx(7 / 6, abs=1e-4) and vlc[1] < 0.0  # a return's interval is not clipped to [0, 1]
    assert over["policies"]["vlc"]["alignment"] is None  # no seed had an alignment
    assert over["success_auc"] == [0.5, 0.0, 1.0] and over["success_auc_seeds"] == 2  # seed 1 never failed: no AUC
    # Pooled over the six episodes: successes 2, 0, 0, 1 against failures 1, 3.
    assert over["success_auc_pooled"] == pytest.approx(1 / 8) and over["successes"] == 4 and over["episodes"] == 6
    assert over["policies"]["vlc"]["vlc_return_held"][0] == pytest.approx(7 / 6 + 1.0, abs=1e-4)
    assert over["success_auc_held"] == over["success_auc"] and over["success_auc_held_pooled"] == pytest.approx(1 / 8)
    assert over["policies"]["vlc"]["return_scale"][0] == 2.0 and over["policies"]["vlc"]["return_scale_held"][0] == 4.0


def test_the_held_return_keeps_the_reward_of_the_first_success():
    rewards = np.array([0.1, 0.4, 0.2, -0.3])  # (T,): steps 1-4
    np.testing.assert_allclose(held(rewards, first=2), [0.1, 0.4, 0.4, 0.4])  # step 2 succeeded first
    np.testing.assert_allclose(held(rewards, first=None), rewards)
    assert held(rewards, first=1).tolist() == [0.1] * 4 and rewards.tolist() == [0.1, 0.4, 0.2, -0.3]


def test_the_return_scale_is_the_actors_scaler_over_the_policys_episodes():
    falls = {"vlc_reward": [0.0, 1.0, 1.0, 0.0, -1.0], "first_success": 2}  # succeeds at step 2, then the score falls
    never = {"vlc_reward": [0.0, 0.5, 0.0, 0.5, 0.0], "first_success": None}

    def deviation(*rewards: list[float]) -> float:
        scaler = ReturnScaler(0.9)
        for episode in rewards:
            for t, reward in enumerate(episode):
                scaler(reward, terminated=t == len(episode) - 1)
        return math.sqrt(scaler.returns.var)

    scored, held_scale = return_scale([falls, never], 0.9, hold=False), return_scale([falls, never], 0.9, hold=True)
    assert scored == pytest.approx(deviation(falls["vlc_reward"], never["vlc_reward"]), abs=1e-4)
    assert held_scale == pytest.approx(deviation([0.0, 1.0, 1.0, 1.0, 1.0], never["vlc_reward"]), abs=1e-4)
    assert held_scale != scored and return_scale([never], 0.9, hold=True) == return_scale([never], 0.9, hold=False)


def test_a_policy_that_was_never_trained_is_named(rl_out):
    with pytest.raises(ValueError, match="reach-v3-vlc-0"):
        ProbeBench(runs=rl_out, tasks=("reach-v3",), policies=("dense", "vlc"))
    with pytest.raises(ValueError, match="not a vlc-bench rl output"):
        ProbeBench(runs=rl_out / "critic", tasks=("reach-v3",), policies=("random",))


def _episode(success: bool, vlc: list[float], held_share: float | None = None) -> dict:
    return {"success": success, "success_held": held_share, "dense_return": 1.0, "vlc_return": sum(vlc), "vlc_return_held": sum(vlc) + success,
            "first_success": 1 if success else None, "alignment": None, "vlc_reward": vlc, "dense_reward": [0.5] * len(vlc)}  # fmt: skip


def test_report_only_summarises_the_saved_episodes_again_leaving_the_expert_out_of_the_auc(rl_out, capsys):
    policies = {
        "random": {"episodes": [_episode(False, [0.3, 0.3]), _episode(True, [0.1, 0.1])]},
        "expert": {"episodes": [_episode(True, [-5.0, -5.0], 0.5), _episode(True, [-5.0, -5.0], 1.0)]},  # a
        # reference: were it pooled, the AUC would fall
    }
    seeds = {"0": {"critic": "critic", "policies": policies}, "1": {"critic": "critic", "policies": policies}}
    out = rl_out / "saved-probe"
    out.with_suffix(".json").write_text(
        json.dumps({"config": {}, "tasks": {"reach-v3": {"critic": "critic", "seeds": seeds}}})
    )
    bench = ProbeBench(
        runs=rl_out, tasks=("reach-v3",), policies=("random", "expert", "vlc"), seeds=2, out=out, report_only=True
    )  # fmt: skip; rl_out has no vlc run: nothing is replayed
    task = run(bench)["tasks"]["reach-v3"]
    # random's success returns 0.2 (held 1.2) against its failure's 0.6; pooled, the expert's -10 (held -9) would make the held AUC 1/3.
    assert task["seeds"]["0"]["success_auc"] == 0.0 and task["seeds"]["0"]["success_auc_held"] == 1.0
    assert task["over_seeds"]["success_auc_held_pooled"] == 1.0 and task["over_seeds"]["episodes"] == 4
    assert task["over_seeds"]["policies"]["expert"]["success"] == [1.0, 1.0, 1.0]
    # success held: the mean share over the successful episodes; None where no episode says (random's, as before the column)
    assert task["seeds"]["0"]["policies"]["expert"]["success_held"] == 0.75
    assert task["over_seeds"]["policies"]["expert"]["success_held"] == [0.75, 0.75, 0.75]
    assert task["seeds"]["0"]["policies"]["random"]["success_held"] is None
    assert task["over_seeds"]["policies"]["random"]["success_held"] is None
    assert json.loads(out.with_suffix(".json").read_text())["tasks"]["reach-v3"]["over_seeds"] == task["over_seeds"]
    assert (
        out.with_suffix(".png").stat().st_size > 0
        and "| reach-v3 | expert | 100% [100%, 100%] | 75% [75%, 75%] |" in capsys.readouterr().out
    )
    with pytest.raises(ValueError, match="--report-only: no"):
        ProbeBench(runs=rl_out, tasks=("reach-v3",), out=rl_out / "nothing", report_only=True)
