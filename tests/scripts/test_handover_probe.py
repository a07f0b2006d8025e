"""scripts/handover_probe.py: a policy's episode handed to the scripted expert, scored from the handover on."""

import json

import numpy as np
import pytest


def test_the_dip_is_the_fall_below_the_handover_score_before_the_first_success(script_module):
    script = script_module("handover_probe")
    scores = np.array([0.0, 0.5, 0.5, 0.2, 0.4, 0.9, 0.1])  # (T + 1,): a valley after step 2, success at 5
    success = np.array([False, False, False, False, False, True, False])
    row = script.from_handover(scores, success, 2, gamma=1.0)
    assert row["score_at"] == 0.5 and row["first_success"] == 5
    assert row["dip"] == pytest.approx(0.3)  # down to 0.2; the fall after the success (0.1) is not the way up
    assert row["return_after"] == pytest.approx(0.2 + 0.4 + 0.9 + 0.1)  # steps 3..6's scores minus score_0
    assert row["vlc_reward"] == [0.5, 0.5, 0.2, 0.4, 0.9, 0.1]
    # no success: the valley counts to the episode's end; a score that only rises has no dip
    assert script.from_handover(scores, np.zeros(7, bool), 2, 1.0)["dip"] == pytest.approx(0.4)
    assert script.from_handover(np.arange(7.0), np.zeros(7, bool), 3, 1.0)["dip"] == 0.0
    assert script.from_handover(scores, success, 2, gamma=0.5)["discounted_after"] == pytest.approx(
        0.2 + 0.5 * 0.4 + 0.25 * 0.9 + 0.125 * 0.1, abs=1e-3
    )  # rounded to 3 places


def test_compare_pairs_each_handover_with_the_policy_alone_on_its_scene(script_module):
    script = script_module("handover_probe")
    alone = [{"success": False, "score_at": 0.4, "return_after": 10.0, "discounted_after": 5.0, "dip": 0.0}] * 2
    handed = [
        {"success": True, "score_at": 0.4, "return_after": 30.0, "discounted_after": 9.0, "dip": 0.1},
        {"success": False, "score_at": 0.4, "return_after": 4.0, "discounted_after": 3.0, "dip": 0.5},
    ]
    row = script.compare(alone, handed)
    assert row["successes"] == 1 and row["alone_successes"] == 0
    assert row["gain"] == 7.0 and row["gain_positive"] == 1 and row["discounted_gain"] == 1.0
    assert row["dip_mean"] == 0.3 and row["dip_max"] == 0.5 and row["same_start"]
    assert not script.compare(alone, [{**handed[0], "score_at": 0.9}, handed[1]])["same_start"]


def test_handover_hands_the_arm_to_a_fresh_still_expert_at_its_step(monkeypatch, script_module):
    script = script_module("handover_probe")
    experts = []

    class Still:  # stands in for StillAfterSuccess: records its episode's steps and what it is told
        def __init__(self, task):
            self.steps, self.told_of = [], []
            experts.append(self)

        def __call__(self, obs, t):
            self.steps.append(t)
            return np.zeros(4, np.float32)

        def told(self, success):
            self.told_of.append(success)

    monkeypatch.setattr(script, "StillAfterSuccess", Still)
    handover = script.Handover(lambda obs, t: np.ones(4, np.float32), 3, "reach-v3")
    actions = [handover(None, t)[0] for t in range(5)]
    handover.told(True)
    assert actions == [1, 1, 1, 0, 0]  # steps 0-2 the policy's, then the expert's
    assert experts[-1].steps == [3, 4] and experts[-1].told_of == [True]
    handover(None, 0)  # a new episode: a fresh expert, nothing succeeded yet
    assert len(experts) == 3 and experts[-1].steps == []


@pytest.mark.slow  # ~11 s of real episodes and rendering: make test-all
def test_main_scores_a_random_policy_and_its_handovers_on_real_episodes(tmp_path, script_module):
    import torch

    from vlc_service import checkpoint
    from vlc_service.model import Critic, ModelConfig

    script = script_module("handover_probe")
    torch.manual_seed(0)
    critic = tmp_path / "tiny"
    checkpoint.save(critic, Critic(ModelConfig.tiny()), extra={"render": {"width": 32, "height": 32}})
    out = tmp_path / "handover"
    result = script.main(["--task", "window-close-v3", "--policy", "random", "--critic", str(critic),
                          "--episodes", "2", "--steps", "12", "--handover", "4", "8", "--out", str(out)])  # fmt: skip
    assert set(result["rows"]) == {4, 8} and result["rows"][4]["episodes"] == 2
    saved = json.loads(out.with_suffix(".json").read_text())
    assert len(saved["episodes"]["alone"]) == 2 and len(saved["episodes"]["8"][0]["vlc_reward"]) == 12
    assert out.with_suffix(".png").stat().st_size > 0


def test_bad_input_is_a_clear_error(tmp_path, capsys, script_module):
    script = script_module("handover_probe")
    with pytest.raises(SystemExit):
        script.parse(["--task", "window-close-v3"])  # no runs, no critic
    assert "no critic" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        script.parse(["--task", "window-close-v3", "--critic", "x", "--steps", "50", "--handover", "50"])
    assert "--handover steps must lie in 1..49" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="has no"):
        script.main(["--task", "window-close-v3", "--critic", str(tmp_path), "--steps", "10", "--handover", "5"])
    with pytest.raises(SystemExit, match="unknown Meta-World v3 task"):
        script.main(["--task", "nope-v3", "--critic", str(tmp_path), "--steps", "10", "--handover", "5"])


def test_the_critic_and_episode_length_default_to_the_runs_settings(tmp_path, script_module):
    script = script_module("handover_probe")
    config = {"checkpoint": "models/a", "held_out_checkpoint": "models/b", "held_out_tasks": ["door-close-v3"],
              "episode_steps": 150, "sac": {"gamma": 0.98}}  # fmt: skip
    (tmp_path / "results.json").write_text(json.dumps({"config": config}))
    seen = script.parse(["--runs", str(tmp_path), "--task", "window-close-v3"])
    assert (str(seen.critic), seen.steps, seen.gamma) == ("models/a", 150, 0.98)
    held_out = script.parse(["--runs", str(tmp_path), "--task", "door-close-v3", "--steps", "80", "--handover", "40"])
    assert (str(held_out.critic), held_out.steps) == ("models/b", 80)  # the critic that rewarded a held-out task
