"""Clip sampling: rewound clips on a hand-made episode, batches with rewinds, feature noise."""

import numpy as np
import pytest

from vlc_trainer.clips import BatchSampler, FeatureNoise, rewound_indices


@pytest.mark.parametrize("n", [3, 5, 12, 40, 101])
def test_a_rewound_clip_goes_forward_to_a_peak_then_strictly_back(n):
    rng = np.random.default_rng(n)
    for _ in range(200):
        indices, turn = rewound_indices(n, rng, 12)
        assert indices.shape == (12,) and 2 <= turn <= 10
        forward, backward = indices[:turn], indices[turn:]
        assert forward[0] == 0 and np.all(np.diff(forward) >= 0)  # time runs forward from the start
        assert backward[0] < forward[-1]  # then turns at the peak
        assert np.all(np.diff(backward) <= 0) and 0 <= backward.min()  # and only runs back
        assert indices.max() < n


def test_rewinding_needs_three_frames():
    with pytest.raises(ValueError, match=">= 3 frames"):
        rewound_indices(2, np.random.default_rng(0), 12)


class Record:
    def __init__(self, id, caption, n_frames):
        self.id, self.caption, self.n_frames = id, caption, n_frames


class FrameNumberStore:
    """A hand-made store whose "frame" i is the number i: a clip shows which frames it holds."""

    def clip(self, record, indices):
        return np.asarray(indices, dtype=np.float32)[:, None]  # (T, 1)


def test_a_batch_appends_rewound_copies_of_its_successes_after_the_failures():
    successes = [Record(f"s{i}", f"caption {i}", 30) for i in range(4)]
    failures = [Record(f"f{i}", "caption 0", 30) for i in range(3)]
    sampler = BatchSampler(successes, failures, FrameNumberStore(), 4, 3, np.random.default_rng(0),
                           rewinds_per_batch=2, frames=12)  # fmt: skip
    batch = sampler.sample()
    assert batch.videos.shape == (4 + 3 + 2, 12, 1)
    assert len(batch.rewind_captions) == len(batch.rewind_turns) == 2
    for r, (caption, turn) in enumerate(zip(batch.rewind_captions, batch.rewind_turns, strict=True)):
        frames = batch.videos[7 + r, :, 0]
        assert batch.ids[7 + r] == batch.ids[caption]  # a rewound copy of that caption's success
        assert np.all(np.diff(frames[turn:]) <= 0) and frames[turn] < frames[turn - 1]
    plain = BatchSampler(successes, failures, FrameNumberStore(), 4, 3, np.random.default_rng(0), frames=12).sample()
    assert plain.videos.shape[0] == 7 and plain.rewind_captions == []


def test_feature_noise_scales_with_the_features():
    clip = np.random.default_rng(0).standard_normal((12, 64)).astype(np.float16) * 10
    noisy = FeatureNoise(0.1, np.random.default_rng(1))(clip)
    assert noisy.dtype == np.float32
    ratio = (noisy - clip).std() / clip.astype(np.float32).std()
    assert 0.08 < ratio < 0.12


def test_paraphrases_word_each_caption_of_a_batch_at_random():
    from vlc_client.tasks import MW50, caption_of
    from vlc_trainer.text import paraphrases_of

    assert all(len(paraphrases_of(task)) == 3 for task in MW50)
    assert all(caption_of(task) not in paraphrases_of(task) for task in MW50)
    successes = [Record(f"s{i}", f"caption {i}", 30) for i in range(2)]
    words = {"caption 0": ("caption 0", "zero"), "caption 1": ("caption 1", "one")}
    sampler = BatchSampler(successes, [], FrameNumberStore(), 2, 0, np.random.default_rng(0),
                           variants=lambda r: words[r.caption], frames=12)  # fmt: skip
    seen = set()
    for _ in range(30):
        batch = sampler.sample()
        for caption, id in zip(batch.captions, batch.ids, strict=False):
            assert caption in words[f"caption {id[1]}"]  # a wording of its own video's caption
            seen.add(caption)
    assert seen == {"caption 0", "zero", "caption 1", "one"}


def test_same_task_failures_come_from_the_batch_captions_tasks():
    successes = [Record(f"s{i}", f"caption {i}", 30) for i in range(10)]
    failures = [Record(f"f{c}-{j}", f"caption {c}", 30) for c in range(10) for j in range(5)]
    by_id = {r.id: r for r in failures}
    for seed in range(20):
        rng = np.random.default_rng(seed)
        batch = BatchSampler(
            successes, failures, FrameNumberStore(), 4, 6, rng, same_task_failures=4, frames=12
        ).sample()
        picked = [by_id[i] for i in batch.ids[4:]]
        assert len(picked) == len(set(batch.ids[4:])) == 6  # 4 hard + 2 random, never the same twice
        assert [r.caption for r in picked[:4]] == batch.captions  # one of each caption's own task, in turn
    # With no failures of a caption's task, its share is drawn at random instead.
    lonely = BatchSampler(successes[:1], failures[5:], FrameNumberStore(), 1, 3, np.random.default_rng(0),
                          same_task_failures=3, frames=12).sample()  # fmt: skip
    assert len(set(lonely.ids[1:])) == 3


def test_the_paper_batch_is_unchanged_by_the_same_task_option_at_zero():
    successes = [Record(f"s{i}", f"caption {i}", 30) for i in range(10)]
    failures = [Record(f"f{c}-{j}", f"caption {c}", 30) for c in range(10) for j in range(5)]
    a = BatchSampler(successes, failures, FrameNumberStore(), 4, 6, np.random.default_rng(3), frames=12).sample()
    rng = np.random.default_rng(3)
    captions = list(rng.choice(sorted(r.caption for r in successes), 4, replace=False))
    rng.integers(1, size=4)  # one success per caption (each caption has one)
    expected = [failures[i].id for i in rng.choice(len(failures), 6, replace=False)]
    assert a.captions == captions and a.ids[4:] == expected


def test_a_batch_carries_each_clips_dense_reward_and_own_caption_row():
    # The reward of frame i of an episode is 10 * i + its number: the batch shows which it took.
    successes = [Record(f"s{i}", f"caption {i}", 30) for i in range(4)]
    failures = [Record("f0", "caption 1", 30), Record("f1", "caption 9", 30)]
    number = {r.id: k for k, r in enumerate(successes + failures)}
    rewards = lambda r: 10.0 * np.arange(r.n_frames) + number[r.id]  # noqa: E731
    sampler = BatchSampler(successes, failures, FrameNumberStore(), 4, 2, np.random.default_rng(0),
                           rewinds_per_batch=1, rewards=rewards, frames=12)  # fmt: skip
    batch = sampler.sample()
    assert batch.rewards.shape == (4 + 2 + 1, 12)
    frames = batch.videos[:, :, 0]  # (V, T): the frame numbers each clip holds
    expected = 10.0 * frames + np.array([number[i] for i in batch.ids])[:, None]
    np.testing.assert_array_equal(batch.rewards, expected)  # rewinds too: their frames' rewards
    rows = {c: i for i, c in enumerate(batch.captions)}
    assert batch.own_captions[:4] == [0, 1, 2, 3]
    caption_of = {r.id: r.caption for r in failures}
    expected_rows = [rows.get(caption_of[i], -1) for i in batch.ids[4:6]]
    assert batch.own_captions[4:6] == expected_rows and sorted(expected_rows) == [-1, rows["caption 1"]]  # 9: none
    assert batch.own_captions[6] == batch.rewind_captions[0]
    plain = BatchSampler(successes, failures, FrameNumberStore(), 4, 2, np.random.default_rng(0), frames=12).sample()
    assert plain.rewards is None


def test_frame_rewards_reads_the_reward_that_led_to_each_stored_frame(tmp_path):
    from vlc_trainer.clips import frame_rewards

    class Data:
        root = tmp_path

    np.savez(tmp_path / "e.npz", rewards=np.arange(1.0, 11.0), frame_steps=np.array([0, 2, 4, 10]))

    class One:
        file = "e.npz"

    # rewards[s - 1] led to step s; step 0 takes the first reward.
    np.testing.assert_array_equal(frame_rewards(Data(), One()), [1.0, 2.0, 4.0, 10.0])
