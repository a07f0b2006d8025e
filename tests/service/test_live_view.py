"""The live view's logger on its own: gathered reward points, one column per episode, nothing lost."""

import numpy as np
import pytest
from rerun.chunk import RrdReader

from vlc_client.rerun_target import RerunTarget
from vlc_service.live_view import RerunLimits, RewardLog, Step


def scalars_by_entity(path) -> dict[str, list[tuple[int, float]]]:
    """{entity: [(step, reward), ...]} of every Scalars row in an .rrd, in step order."""
    points: dict[str, list[tuple[int, float]]] = {}
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        if "Scalars:scalars" not in batch.schema.names:
            continue
        steps = batch.column("step").to_pylist() if "step" in batch.schema.names else [None] * batch.num_rows
        for step, value in zip(steps, batch.column("Scalars:scalars").to_pylist(), strict=True):
            points.setdefault(str(chunk.entity_path), []).append((step, value[0]))
    return {entity: sorted(rows) for entity, rows in points.items()}


def counted_sends(view: RewardLog) -> list[str]:
    """The entity of every send_columns call the view makes from now on (the calls still go through)."""
    calls, send = [], view.recording.send_columns
    view.recording.send_columns = lambda path, **kw: (calls.append(path), send(path, **kw))
    return calls


def step(actor: str, episode: str, t: int, last: bool = False) -> Step:
    return Step(actor, episode, t, "reach the goal", reward=t / 10, last=last, success=None, frame=None)


def test_points_offered_in_many_batches_are_sent_as_one_column_per_episode(tmp_path):
    rrd = tmp_path / "view.rrd"
    view = RewardLog(RerunTarget.parse(f"save:{rrd}"), namespace="t", limits=RerunLimits(flush_s=5.0))
    calls = counted_sends(view)
    for t in range(20):  # two actors, one batch per step, as the server offers them
        view.steps([step("arm-1", "ep-1", t, last=t == 19), step("arm-2", "ep-2", t)])
    view.close()  # within flush_s: the close sends what was gathered
    assert sorted(calls) == ["vlc/t/reward/arm-1/ep-1", "vlc/t/reward/arm-2/ep-2"]
    points = scalars_by_entity(rrd)
    expected = [(t, pytest.approx(t / 10)) for t in range(20)]
    assert points["/vlc/t/reward/arm-1/ep-1"] == expected
    assert points["/vlc/t/reward/arm-2/ep-2"] == expected


def test_a_short_flush_interval_sends_while_the_episode_runs(tmp_path):
    rrd = tmp_path / "view.rrd"
    view = RewardLog(RerunTarget.parse(f"save:{rrd}"), namespace="t", limits=RerunLimits(flush_s=0.0))
    calls = counted_sends(view)
    frame = np.zeros((96, 96, 3), np.uint8)
    for t in range(3):
        view.steps([Step("arm-1", "ep-1", t, "reach the goal", 0.5, t == 2, t == 2 or None, frame)])
    view.close()
    assert 1 <= len(calls) <= 3  # each batch found the deadline passed, unless the thread fell behind
    assert [t for t, _ in scalars_by_entity(rrd)["/vlc/t/reward/arm-1/ep-1"]] == [0, 1, 2]


def test_limits_reject_a_negative_or_huge_flush_interval():
    for bad in (-1.0, 60.0):
        with pytest.raises(ValueError, match="Rerun limits"):
            RerunLimits(flush_s=bad)
