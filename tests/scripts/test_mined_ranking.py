"""scripts/mined_ranking.py: the mined set's ranking per caption, and its interval over scenes."""

from types import SimpleNamespace

import pytest


def episode(policy: str, scene: int, success: bool) -> SimpleNamespace:
    source = f"mine_policies:window-close-v3/{policy}-1/40000/{scene}"
    return SimpleNamespace(record=SimpleNamespace(caption="close the window", success=success, source=source))


def test_a_set_ranked_right_on_every_scene_has_an_interval_of_one_point(script_module):
    script = script_module("mined_ranking")
    episodes = [episode(p, s, p == "still") for s in range(6) for p in ("still", "vlc")]
    returns = [1.0 if e.record.success else 0.0 for e in episodes]
    assert script.scene_interval(episodes, returns, 200) == (1.0, 1.0)


def test_the_interval_resamples_scenes_and_spans_a_mixed_set(script_module):
    script = script_module("mined_ranking")
    # scenes 0-3 ranked right, scenes 4-5 wrong: the point figure's interval is wide and holds it
    episodes = [episode(p, s, p == "still") for s in range(6) for p in ("still", "vlc")]
    returns = [(1.0 if e.record.success else 0.0) * (1 if int(e.record.source[-1]) < 4 else -1) for e in episodes]
    figure = script.ranking(episodes, returns)
    low, high = script.scene_interval(episodes, returns, 500)
    assert 0.0 <= low < figure < high <= 1.0
    # one scene's episodes always travel together: the same returns with every scene alike give one point
    alike = [episode(p, 0, p == "still") for _ in range(6) for p in ("still", "vlc")]
    assert script.scene_interval(alike, returns, 200)[0] == script.scene_interval(alike, returns, 200)[1]


def test_a_bad_bootstrap_count_or_a_missing_checkpoint_is_a_usage_error(script_module):
    script = script_module("mined_ranking")
    assert script.parse(["--bootstrap", "500", "runs/x", "models/a", "models/b"]) == (
        ["runs/x", "models/a", "models/b"],
        500,
    )
    with pytest.raises(SystemExit, match="--bootstrap takes a number"):
        script.parse(["--bootstrap", "many", "runs/x", "models/vlc-mw50"])
    with pytest.raises(SystemExit, match="One JSON line per checkpoint"):  # the usage
        script.parse(["runs/x"])
