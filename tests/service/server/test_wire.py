"""server/wire.py: the identity peek over raw protobuf bytes, the observation checks, the answers."""

import numpy as np
import pytest

from vlc_client import codec
from vlc_client.proto import Error, ErrorCode, Observation, Reward
from vlc_service.server.wire import Identity, _varint, decode_observation, encode_answer, peek_identity
from vlc_service.streaming import Rejected, Scored, StepInput


def observation(**fields) -> Observation:
    frame = np.arange(4 * 5 * 3, dtype=np.uint8).reshape(4, 5, 3)
    base = dict(actor_id="arm", episode_id="ep-1", step=7, caption="open the drawer", image=codec.encode_rgb8(frame),
                stamp_ns=123456789, last=True)  # fmt: skip
    return Observation(**{**base, **fields})


def test_varints_decode_as_protobuf_writes_them():
    for value in (1, 127, 128, 300, 2**32 - 1, 2**63, 2**64 - 1):  # 2**64 - 1: ten bytes, the longest
        raw = Observation(stamp_ns=value).SerializeToString()[1:]  # field 6's varint, its tag byte dropped
        assert _varint(raw, 0) == (value, len(raw))
    with pytest.raises(IndexError):
        _varint(bytes([0xFF] * 11), 0)  # an eleventh continuation byte: no protobuf varint is that long
    with pytest.raises(IndexError):
        _varint(b"\x80", 0)  # cut short


def test_the_peek_reads_episode_and_step_from_a_prefix_and_the_stamp_only_past_the_image():
    payload = observation().SerializeToString()
    image_at = payload.index(b"rgb8")
    assert peek_identity("arm", payload[:image_at]) == Identity("arm", "ep-1", 7, 0)
    assert peek_identity("arm", payload) == Identity("arm", "ep-1", 7, 123456789)
    routed = observation(server_id="replica-2").SerializeToString()  # a running episode's replica, after the image
    assert peek_identity("arm", routed).served_by == "replica-2"


@pytest.mark.parametrize(
    "prefix",
    [
        b"",
        b"\xff",  # a varint cut short
        b"\x12\xff\xff\xff",  # a length varint cut short
        b"\x12\x7fep",  # a length past the end
        bytes([0x18] + [0xFF] * 12),  # a varint over 64 bits
        b"\x1d\x00\x00\x00\x00",  # a fixed32 field: not ours, the peek stops
        b"\x00\x00\x00",
    ],
)
def test_malformed_bytes_end_the_peek_without_raising(prefix):
    who = peek_identity("arm", prefix)
    assert who.actor_id == "arm" and who.episode_id == "" and who.stamp_ns == 0


def test_an_episode_read_before_a_malformed_field_is_kept():
    assert peek_identity("arm", b"\x12\x04ep-2" + b"\xff").episode_id == "ep-2"
    assert peek_identity("arm", b"\x12\x02\xff\xfe").episode_id == "\ufffd\ufffd"  # bad UTF-8: replaced, not raised


def test_a_good_observation_becomes_a_step_input():
    who, item = decode_observation("arm", observation().SerializeToString())
    assert who == Identity("arm", "ep-1", 7, 123456789)
    assert isinstance(item, StepInput) and item.step == 7 and item.last and item.caption == "open the drawer"
    assert item.success is None  # not sent: unknown, not False
    np.testing.assert_array_equal(item.frame, np.arange(60, dtype=np.uint8).reshape(4, 5, 3))


@pytest.mark.parametrize(
    "payload, code, says",
    [
        (b"\xff\xff\xff", ErrorCode.ERROR_CODE_UNDECODABLE, "3 bytes that are not an Observation"),
        (observation(actor_id="other").SerializeToString(), ErrorCode.ERROR_CODE_BAD_REQUEST, "key of actor 'arm'"),
        (observation(episode_id="").SerializeToString(), ErrorCode.ERROR_CODE_BAD_REQUEST, "no episode_id"),
        (Observation(episode_id="ep-1", step=1).SerializeToString(), ErrorCode.ERROR_CODE_BAD_IMAGE, "no image"),
    ],
)
def test_bad_observations_are_rejected_with_a_code_that_names_the_problem(payload, code, says):
    _, item = decode_observation("arm", payload)
    assert isinstance(item, Rejected) and item.code == code and says in item.message


def test_pixels_that_do_not_fit_the_declared_size_are_a_bad_image():
    obs = observation()
    obs.image.data = obs.image.data[:-1]  # truncated pixels
    who, item = decode_observation("arm", obs.SerializeToString())
    assert isinstance(item, Rejected) and item.code == ErrorCode.ERROR_CODE_BAD_IMAGE and who.step == 7


@pytest.mark.parametrize("flag", [True, False])
def test_the_success_flag_travels_with_the_step(flag):
    _, item = decode_observation("arm", observation(success=flag).SerializeToString())
    assert item.success is flag


def test_answers_are_addressed_to_the_observation_they_answer():
    who = Identity("arm", "ep-1", 7, 99)
    reward = Reward.FromString(encode_answer(who, Scored(0.5, 0.25, "vlc-x"), server_us=12, server_id="r1"))
    assert reward.server_id == "r1"
    assert (reward.actor_id, reward.episode_id, reward.step, reward.stamp_ns) == ("arm", "ep-1", 7, 99)
    assert (reward.score, reward.reward, reward.model_version, reward.server_us) == (0.5, 0.25, "vlc-x", 12)
    error = Error.FromString(encode_answer(who, Rejected(ErrorCode.ERROR_CODE_STEP_GAP, "skips"), server_us=3))
    assert (error.step, error.code, error.message, error.stamp_ns) == (7, ErrorCode.ERROR_CODE_STEP_GAP, "skips", 99)
