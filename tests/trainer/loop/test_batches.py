"""The closed loop's on-policy batch: no model, no bus, just which clips go where."""

import numpy as np

from vlc_client.tasks import caption_of
from vlc_service.episodes import FinishedEpisode
from vlc_trainer.loop.batches import OnPolicyBatches
from vlc_trainer.loop.ring import OnPolicyEpisode, record_of

SPEC = {"tower": "t", "render": {"width": 32, "height": 32}}
REACH, DRAWER, DOOR = caption_of("reach-v3"), caption_of("drawer-open-v3"), caption_of("door-close-v3")


def on_policy(caption: str, success: bool, name: str, value: float) -> OnPolicyEpisode:
    frozen = np.full((10, 4), value, np.float16)  # (steps, features): each episode recognisable by its value
    episode = FinishedEpisode(
        "a0", name, caption, "vlc-x", frozen, np.zeros(10, np.float32), 3 if success else -1, SPEC
    )
    return OnPolicyEpisode(record_of(episode, 0), episode, 0)


class OfflineStore:
    """An offline success of each caption, its clips all -1."""

    def __init__(self, captions):
        self.records = {c: on_policy(c, True, f"offline-{i}", -1.0).record for i, c in enumerate(captions)}

    def clip(self, record, indices):
        return np.full((len(indices), 4), -1.0, np.float16)  # (T, 4)


def test_rows_are_the_on_policy_captions_with_a_success_and_failures_are_columns_of_their_own_caption():
    episodes = [
        on_policy(REACH, True, "s", 1.0),
        on_policy(REACH, False, "f1", 2.0),
        on_policy(DRAWER, False, "f2", 3.0),
    ]
    offline = OfflineStore([REACH, DOOR])  # drawer-open has no success anywhere: no row, only its failure
    batches = OnPolicyBatches(episodes, {c: [r] for c, r in offline.records.items()}, offline, np.random.default_rng(0),
                              captions_per_batch=2, failures_per_batch=2, frames=4, p_on_policy=1.0)  # fmt: skip
    for _ in range(5):
        batch, captions = batches.sample()
        assert batch.captions == [REACH, DOOR]  # reach's row, then offline door-close for contrast
        assert batch.videos.shape == (4, 4, 4)  # 2 rows' successes + 2 failures, 4 frames each
        assert batch.videos[0, 0, 0] == 1.0  # p_on_policy 1: reach's row holds its own on-policy success
        assert batch.videos[1, 0, 0] == -1.0  # door-close's is offline
        failures = sorted(float(v) for v in batch.videos[2:, 0, 0])
        assert failures == [2.0, 3.0]  # the failures are columns
        by_value = {float(v[0, 0]): own for v, own in zip(batch.videos, batch.own_captions, strict=True)}
        assert by_value[2.0] == 0 and by_value[3.0] == -1  # reach's failure is its row's negative; drawer's has no row
        assert captions[2:] and set(captions[2:]) == {REACH, DRAWER}
    assert not batches.empty and OnPolicyBatches([], {}, offline, np.random.default_rng(0), captions_per_batch=2,
                                                 failures_per_batch=2, frames=4).empty  # fmt: skip


def test_without_an_on_policy_success_a_row_takes_an_offline_one():
    episodes = [on_policy(REACH, False, "f", 2.0)]
    offline = OfflineStore([REACH])
    batches = OnPolicyBatches(episodes, {c: [r] for c, r in offline.records.items()}, offline, np.random.default_rng(1),
                              captions_per_batch=1, failures_per_batch=1, frames=3, p_on_policy=1.0)  # fmt: skip
    batch, _ = batches.sample()
    assert batch.captions == [REACH] and batch.videos[0, 0, 0] == -1.0 and batch.own_captions == [0, 0]
