"""Clip sampling on hand-made records: the paper's batch, each clip's caption row, frame rewards."""

import numpy as np

from vlc_trainer.clips import BatchSampler


class Record:
    def __init__(self, id, caption, n_frames):
        self.id, self.caption, self.n_frames = id, caption, n_frames


class FrameNumberStore:
    """A hand-made store whose "frame" i is the number i: a clip shows which frames it holds."""

    def clip(self, record, indices):
        return np.asarray(indices, dtype=np.float32)[:, None]  # (T, 1)


def test_the_paper_batch_is_one_success_per_caption_then_failures_of_any_task():
    successes = [Record(f"s{i}", f"caption {i}", 30) for i in range(10)]
    failures = [Record(f"f{c}-{j}", f"caption {c}", 30) for c in range(10) for j in range(5)]
    a = BatchSampler(successes, failures, FrameNumberStore(), 4, 6, np.random.default_rng(3), frames=12).sample()
    rng = np.random.default_rng(3)
    captions = list(rng.choice(sorted(r.caption for r in successes), 4, replace=False))
    rng.integers(1, size=4)  # one success per caption (each caption has one)
    expected = [failures[i].id for i in rng.choice(len(failures), 6, replace=False)]
    assert a.captions == captions and a.ids[4:] == expected and len(set(a.ids[4:])) == 6
    assert a.videos.shape == (4 + 6, 12, 1)
    frames = a.videos[:, :, 0]  # (V, T): one frame drawn in each of 12 intervals, in order
    assert np.all(np.diff(frames, axis=1) > 0) and frames.max() < 30


def test_a_batch_names_each_clips_own_caption_row():
    successes = [Record(f"s{i}", f"caption {i}", 30) for i in range(4)]
    failures = [Record("f0", "caption 1", 30), Record("f1", "caption 9", 30)]
    batch = BatchSampler(successes, failures, FrameNumberStore(), 4, 2, np.random.default_rng(0), frames=12).sample()
    rows = {c: i for i, c in enumerate(batch.captions)}
    assert batch.own_captions[:4] == [0, 1, 2, 3]
    caption_of = {r.id: r.caption for r in failures}
    expected_rows = [rows.get(caption_of[i], -1) for i in batch.ids[4:6]]
    assert batch.own_captions[4:6] == expected_rows and sorted(expected_rows) == [-1, rows["caption 1"]]  # 9: none


def test_frame_rewards_reads_the_reward_that_led_to_each_stored_frame(tmp_path):
    from vlc_trainer.clips import frame_rewards

    class Data:
        root = tmp_path

    np.savez(tmp_path / "e.npz", rewards=np.arange(1.0, 11.0), frame_steps=np.array([0, 2, 4, 10]))

    class One:
        file = "e.npz"

    # rewards[s - 1] led to step s; step 0 takes the first reward.
    np.testing.assert_array_equal(frame_rewards(Data(), One()), [1.0, 2.0, 4.0, 10.0])
