"""One episode on disk: a zlib-compressed `.npz` that loads without pickle.

Arrays (T env steps, F rendered frames, frame i shows the state after step frame_steps[i];
step 0 is the state right after reset):

| name          | dtype   | shape            | what                                           |
|---------------|---------|------------------|------------------------------------------------|
| frames        | uint8   | (F, H, W, 3)     | upright RGB frames                             |
| frame_steps   | int32   | (F,)             | the env step each frame shows, increasing      |
| actions       | float32 | (T, 4)           | the actions taken                              |
| rewards       | float32 | (T,)             | Meta-World's hand-designed dense reward         |
| success       | bool    | (T + 1,)         | the env's success flag after each step          |
| qpos, qvel    | float64 | (T + 1, nq / nv) | simulator state after each step (to re-render)  |
| mocap_pos     | float64 | (T + 1, m, 3)    |                                                |
| mocap_quat    | float64 | (T + 1, m, 4)    |                                                |
| meta          | str     | ()               | the episode's record as JSON (see EpisodeRecord)|
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import pathlib
import zipfile
from typing import Any

import numpy as np

from vlc_client.atomic_files import write_bytes


class DatasetError(Exception):
    """A dataset, manifest or episode file is missing, corrupted or inconsistent."""


@dataclasses.dataclass(frozen=True)
class EpisodeRecord:
    """One manifest line: what an episode is, where it lives, and how it was made."""

    id: str  # "<task>/<policy>-<index>", unique in a dataset
    file: str  # relative to the dataset root
    task: str
    caption: str
    policy: str  # "expert", "noisy-0.7", "expert-stopped", ...
    index: int  # the episode's number among (task, policy)
    success: bool  # the env's own flag at the last step
    length: int  # env steps T
    first_success_step: int | None  # first step with success, if any
    n_frames: int
    frame_stride: int  # k: a frame every k steps (plus the last one)
    camera: str
    width: int
    height: int
    seed: int  # the episode's own seed (action noise, cut point)
    scene_mt1_seed: int  # the scene: task scene_index of MT1(task, seed=scene_mt1_seed)
    scene_index: int
    sha256: str = ""  # of the episode file; empty while it is being written
    # Recorded from the bus (vlc-record): where it came from, and whether it was cut off before
    # its end (then its outcome is unknown and vlc-train leaves it out).
    source: str = ""
    cut: bool = False

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EpisodeRecord:
        names = [f.name for f in dataclasses.fields(cls)]
        optional = {f.name for f in dataclasses.fields(cls) if f.default is not dataclasses.MISSING}
        missing = [n for n in names if n not in data and n not in optional]
        if missing:
            raise DatasetError(f"record lacks field(s) {', '.join(missing)}")
        return cls(**{n: data[n] for n in names if n in data})

    def content_fields(self) -> dict[str, Any]:
        """Every field but the checksum: what the file's own copy must agree with."""
        fields = dataclasses.asdict(self)
        fields.pop("sha256")
        return fields


@dataclasses.dataclass
class EpisodeArrays:
    """One stored episode read back: its record (the index row) and its arrays."""

    record: EpisodeRecord
    frames: np.ndarray  # (F, H, W, 3) uint8
    frame_steps: np.ndarray  # (F,) int32
    actions: np.ndarray  # (T, 4) float32
    rewards: np.ndarray  # (T,) float32
    success: np.ndarray  # (T + 1,) bool
    states: dict[str, np.ndarray]  # qpos, qvel, mocap_pos, mocap_quat, each (T + 1, ...)


STATE_KEYS = ("qpos", "qvel", "mocap_pos", "mocap_quat")
ARRAY_KEYS = ("frames", "frame_steps", "actions", "rewards", "success", *STATE_KEYS)


def sha256_of(path: pathlib.Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_episode(path: pathlib.Path, record: EpisodeRecord, arrays: dict[str, np.ndarray]) -> str:
    """Write atomically (temp file + rename); returns the file's sha256."""
    _check_arrays(record, arrays, where=str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    np.savez_compressed(buffer, meta=np.array(record.to_json()), **{k: arrays[k] for k in ARRAY_KEYS})
    data = buffer.getvalue()
    write_bytes(path, data, fsync=True)
    return hashlib.sha256(data).hexdigest()


def read_episode(path: pathlib.Path, record: EpisodeRecord | None = None) -> EpisodeArrays:
    """Load an episode file; with `record`, check that the file is the one it describes."""
    if not path.is_file():
        raise DatasetError(f"episode file {path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as npz:
            meta = json.loads(str(npz["meta"]))
            arrays = {k: npz[k] for k in ARRAY_KEYS}
    except (zipfile.BadZipFile, OSError, ValueError, KeyError, EOFError) as err:
        raise DatasetError(f"corrupted episode file {path}: {err}") from err
    own = EpisodeRecord.from_dict(meta)
    if record is not None and own.content_fields() != record.content_fields():
        diff = {
            k: (v, own.content_fields()[k]) for k, v in record.content_fields().items() if own.content_fields()[k] != v
        }
        raise DatasetError(
            f"manifest entry {record.id} does not match its file {path}: "
            + ", ".join(f"{k} is {a!r} in the manifest but {b!r} in the file" for k, (a, b) in diff.items())
        )
    _check_arrays(own, arrays, where=str(path))
    return EpisodeArrays(
        record=record or own,
        frames=arrays["frames"],
        frame_steps=arrays["frame_steps"],
        actions=arrays["actions"],
        rewards=arrays["rewards"],
        success=arrays["success"],
        states={k: arrays[k] for k in STATE_KEYS},
    )


def _check_arrays(record: EpisodeRecord, arrays: dict[str, np.ndarray], where: str) -> None:
    """Shapes agree with the record; raises DatasetError naming the first that does not."""
    T, F = record.length, record.n_frames
    expected = {
        "frames": (F, record.height, record.width, 3),
        "frame_steps": (F,),
        "actions": (T, 4),
        "rewards": (T,),
        "success": (T + 1,),
    }
    for key, shape in expected.items():
        if key not in arrays:
            raise DatasetError(f"{where}: missing array {key!r}")
        if tuple(arrays[key].shape) != shape:
            raise DatasetError(f"{where}: {key} has shape {tuple(arrays[key].shape)}, expected {shape}")
    for key in STATE_KEYS:
        if arrays[key].shape[0] != T + 1:
            raise DatasetError(f"{where}: {key} has {arrays[key].shape[0]} rows, expected {T + 1}")
    steps = arrays["frame_steps"]
    if F and (steps[0] != 0 or steps[-1] != T or np.any(np.diff(steps) <= 0)):
        raise DatasetError(f"{where}: frame_steps must rise from 0 to the last step {T}")
    if bool(arrays["success"][-1]) != record.success:
        raise DatasetError(f"{where}: success flag of the last step disagrees with the record")
