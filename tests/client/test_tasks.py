import pytest
from metaworld.env_dict import ALL_V3_ENVIRONMENTS
from metaworld.policies import ENV_POLICY_MAP

from vlc_client.tasks import MW10, MW40, MW50, caption_of, resolve_tasks


def test_captions_cover_exactly_the_v3_tasks_with_experts():
    assert set(MW50) == set(ALL_V3_ENVIRONMENTS) == set(ENV_POLICY_MAP)
    assert len(MW50) == 50 and all(caption_of(t) for t in MW50)


def test_mw10_is_every_fifth_task_from_the_first():
    assert MW10 == (
        "assembly-v3", "button-press-topdown-wall-v3", "coffee-push-v3", "door-open-v3",
        "faucet-open-v3", "handle-pull-side-v3", "pick-out-of-hole-v3", "plate-slide-side-v3",
        "reach-v3", "stick-push-v3",
    )  # fmt: skip
    assert len(MW40) == 40 and not set(MW40) & set(MW10)


def test_resolve_sets_and_lists():
    assert resolve_tasks("MW10") == MW10
    assert resolve_tasks(" reach-v3, drawer-open-v3,reach-v3 ") == ("reach-v3", "drawer-open-v3")


@pytest.mark.parametrize(
    "spec, message", [("reach-v2", "did you mean reach-v3"), ("", "no tasks"), ("reach-v3,nope", "'nope'")]
)
def test_unknown_tasks_are_named(spec, message):
    with pytest.raises(ValueError, match=message):
        resolve_tasks(spec)
