"""From bus bytes to a `StepInput` (or to the Error that names what is wrong with them), and answers to bytes."""

from __future__ import annotations

import dataclasses

import numpy as np

from vlc_client import codec
from vlc_client.proto import Error, ErrorCode, Observation, Reward
from vlc_service.streaming import Rejected, Scored, StepInput


@dataclasses.dataclass(frozen=True)
class Identity:
    """What an answer is addressed to: the key's actor, and the episode and step if readable."""

    actor_id: str
    episode_id: str = ""
    step: int = 0
    stamp_ns: int = 0
    served_by: str = ""
    """Observation.server_id: the replica that answered the episode so far (empty at step 0)."""


def peek_identity(actor_id: str, prefix: bytes) -> Identity:
    """Episode id, step and stamp from the first bytes of a serialized Observation, best effort.

    Used for payloads too large to parse, and by replicas to route a payload before queueing
    it: protobuf writes fields in number order, so the episode id (2) and step (3) come before
    the image (5); the stamp (6) and the serving replica (9) come after it, so they are read
    only when the prefix reaches past the image. Other fields are skipped, never copied.
    Malformed bytes (a truncated or over-long varint, a length past the end, a fixed-width
    field) end the peek with what was read so far; it never raises.
    """
    fields: dict[int, int | bytes] = {}
    pos = 0
    try:
        while pos < len(prefix) and len(fields) < len(_PEEKED):
            tag, pos = _varint(prefix, pos)
            number, wire = tag >> 3, tag & 7
            if wire == 0:
                value, pos = _varint(prefix, pos)
            elif wire == 2:
                length, pos = _varint(prefix, pos)
                if pos + length > len(prefix):
                    break
                value = prefix[pos : pos + length] if number in _PEEKED else b""
                pos += length
            else:
                break
            if number in _PEEKED:
                fields[number] = value
    except IndexError:
        pass
    return Identity(
        actor_id, _text(fields.get(2)), _number(fields.get(3)), _number(fields.get(6)), _text(fields.get(9))
    )


_PEEKED = (2, 3, 6, 9)  # episode_id, step, stamp_ns, server_id


def _text(value: int | bytes | None) -> str:
    return value.decode("utf-8", "replace") if isinstance(value, bytes) else ""


def _number(value: int | bytes | None) -> int:
    return value if isinstance(value, int) else 0


def _varint(data: bytes, pos: int) -> tuple[int, int]:
    value, shift = 0, 0
    while True:
        byte = data[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return value, pos
        shift += 7
        if shift > 63:
            raise IndexError("varint too long")


def decode_observation(actor_id: str, payload: bytes) -> tuple[Identity, StepInput | Rejected]:
    """Parse and check one observation published on the key of `actor_id`."""
    obs = Observation()
    try:
        obs.ParseFromString(payload)
    except Exception:
        why = f"{len(payload)} bytes that are not an Observation"
        return Identity(actor_id), Rejected(ErrorCode.ERROR_CODE_UNDECODABLE, why)
    who = Identity(actor_id, obs.episode_id, obs.step, obs.stamp_ns, obs.server_id)
    if obs.actor_id and obs.actor_id != actor_id:
        why = f"actor_id {obs.actor_id!r} published on the key of actor {actor_id!r}"
        return who, Rejected(ErrorCode.ERROR_CODE_BAD_REQUEST, why)
    if not obs.episode_id:
        return who, Rejected(ErrorCode.ERROR_CODE_BAD_REQUEST, "the observation has no episode_id")
    if not obs.HasField("image"):
        return who, Rejected(ErrorCode.ERROR_CODE_BAD_IMAGE, "the observation has no image")
    try:
        frame = codec.decode_rgb8(obs.image)
    except ValueError as err:
        return who, Rejected(ErrorCode.ERROR_CODE_BAD_IMAGE, str(err))
    success = obs.success if obs.HasField("success") else None
    item = StepInput(actor_id, obs.episode_id, obs.step, obs.caption, np.ascontiguousarray(frame), obs.last, success)
    return who, item


def encode_answer(who: Identity, outcome: Scored | Rejected, server_us: int, server_id: str = "") -> bytes:
    """The serialized Reward (for a score) or Error (for a rejection) of one observation, from `server_id`."""
    if isinstance(outcome, Scored):
        return Reward(
            actor_id=who.actor_id,
            episode_id=who.episode_id,
            step=who.step,
            reward=outcome.reward,
            score=outcome.score,
            model_version=outcome.model_version,
            stamp_ns=who.stamp_ns,
            server_us=server_us,
            server_id=server_id,
        ).SerializeToString()
    return Error(
        actor_id=who.actor_id,
        episode_id=who.episode_id,
        step=who.step,
        code=outcome.code,
        message=outcome.message,
        stamp_ns=who.stamp_ns,
        server_id=server_id,
    ).SerializeToString()
