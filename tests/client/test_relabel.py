"""The closed loop's relabels: the message and an actor's inbox on a real Zenoh session pair."""

import time

import numpy as np
import pytest

from vlc_client import keys
from vlc_client.relabel import RelabelDecodeError, RelabelInbox, RelabelledScores, decode_relabel, encode_relabel


def test_a_relabel_round_trips_its_episodes_scores():
    scores = np.array([0.5, 0.25, -1.0], np.float32)
    batch = decode_relabel(encode_relabel("vlc-new", [RelabelledScores("ep-3", scores, "vlc-old")]))
    assert batch.model_version == "vlc-new" and [e.episode_id for e in batch.episodes] == ["ep-3"]
    np.testing.assert_array_equal(batch.episodes[0].scores, scores)
    assert batch.episodes[0].served_by == "vlc-old"


@pytest.mark.parametrize(
    "payload, why",
    [
        (b"\xff\xff\xff", "not a Relabel"),
        (encode_relabel("", []), "without the model"),
        (encode_relabel("v", [RelabelledScores("e", np.array([np.nan], np.float32), "")]), "finite"),
        (encode_relabel("v", [RelabelledScores("e", np.zeros(0, np.float32), "")]), "finite"),
    ],
    ids=["not-protobuf", "no-model", "nan-score", "no-scores"],  # the payloads hold a time: not stable ids
)
def test_bad_relabels_are_refused_with_the_reason(payload, why):
    with pytest.raises(RelabelDecodeError, match=why):
        decode_relabel(payload)


def test_a_relabel_over_the_byte_limit_is_refused_before_parsing():
    payload = encode_relabel("v", [RelabelledScores("e", np.zeros(100, np.float32), "")])
    with pytest.raises(RelabelDecodeError, match="over the limit"):
        decode_relabel(payload, max_bytes=len(payload) - 1)


def test_the_inbox_gets_its_own_actors_relabels_counts_bad_ones_and_drops_past_its_bound(sessions):
    trainer_side, actor_side = sessions
    inbox = RelabelInbox(actor_side, "test", "arm-1", max_queued=2)
    time.sleep(0.3)  # the subscription reaches the other peer
    good = encode_relabel("v1", [RelabelledScores("ep-0", np.arange(3, dtype=np.float32), "v0")])
    trainer_side.put(keys.loop_relabel("test", "arm-2"), good)  # another actor's: never seen here
    trainer_side.put(keys.loop_relabel("test", "arm-1"), b"junk")
    trainer_side.put(keys.loop_relabel("test", "arm-1"), good)
    trainer_side.put(keys.loop_relabel("test", "arm-1"), good)  # the queue holds 2: dropped
    deadline = time.monotonic() + 5
    while inbox.dropped < 1 and time.monotonic() < deadline:
        time.sleep(0.05)
    batches = inbox.drain()
    assert inbox.refused == 1 and inbox.dropped == 1
    assert [b.model_version for b in batches] == ["v1"]
    inbox.close()
