"""A LeRobot dataset directory (format v3.0), read with pyarrow and PyAV: no LeRobot needed.

    DIR/meta/info.json                           fps, features, the data and video path templates
    DIR/meta/tasks.parquet                       task string -> task_index
    DIR/meta/episodes/chunk-*/file-*.parquet     one row per episode: its tasks, length, rows, video span
    DIR/data/chunk-*/file-*.parquet              one row per frame: index, episode_index, frame_index, ...
    DIR/videos/<camera>/chunk-*/file-*.mp4       several episodes per file, one after another in time

An episode's caption is its task string; its outcome is `next.success` at any of its frames when
the dataset has that column (LeRobot's convention for the env's success flag), else an episode
column `success`, else unknown (None). Cameras are the features of dtype video (or image, PNG
bytes in the data files).
"""

from __future__ import annotations

import dataclasses
import io
import json
import pathlib
from collections.abc import Iterator
from typing import Any

import numpy as np

CODEBASE_VERSION = "v3.0"
SUCCESS_COLUMN = "next.success"


class LeRobotError(ValueError):
    """A directory that is not a readable LeRobot v3.0 dataset; the message names the file."""


def is_lerobot_dataset(path: pathlib.Path) -> bool:
    return (path / "meta" / "info.json").is_file()


@dataclasses.dataclass(frozen=True)
class LeRobotEpisode:
    index: int  # episode_index
    task: str  # its (first) task string: the caption
    length: int  # frames
    success: bool | None  # None: the dataset does not say
    first_row: int  # dataset_from_index: the global `index` of its first frame
    row: dict[str, Any]  # its row of meta/episodes (chunk and file indices, video spans)


class LeRobotDataset:
    """Read access to a LeRobot v3.0 dataset directory (what vlc-score annotates)."""

    def __init__(self, root: str | pathlib.Path) -> None:
        self.root = pathlib.Path(root)
        path = self.root / "meta" / "info.json"
        if not path.is_file():
            raise LeRobotError(f"{self.root} is not a LeRobot dataset: it has no meta/info.json")
        try:
            self.info = json.loads(path.read_text("utf-8"))
        except (OSError, ValueError) as err:
            raise LeRobotError(f"unreadable {path}: {err}") from err
        version = self.info.get("codebase_version")
        if version != CODEBASE_VERSION:
            raise LeRobotError(f"{path}: codebase_version {version!r}; this reader takes {CODEBASE_VERSION!r} "
                               "(convert older datasets with LeRobot's own converter)")  # fmt: skip
        self.fps = float(self.info["fps"])
        self.features: dict[str, dict[str, Any]] = self.info["features"]
        self.cameras = [k for k, f in self.features.items() if f.get("dtype") in ("video", "image")]
        self.episodes = self._read_episodes()

    def __len__(self) -> int:
        return len(self.episodes)

    def __iter__(self) -> Iterator[LeRobotEpisode]:
        return iter(self.episodes)

    def _parquet(self, path: pathlib.Path, columns: list[str] | None = None):
        import pyarrow.parquet as pq

        try:
            return pq.read_table(path, columns=columns)
        except (OSError, ValueError) as err:  # pyarrow's errors are both
            raise LeRobotError(f"unreadable {path}: {err}") from err

    def _read_episodes(self) -> list[LeRobotEpisode]:
        files = sorted((self.root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
        if not files:
            raise LeRobotError(f"{self.root / 'meta' / 'episodes'} has no episode files (chunk-*/file-*.parquet)")
        rows = [r for f in files for r in self._parquet(f).to_pylist()]
        outcomes = self._outcomes(rows)
        episodes = []
        for row in sorted(rows, key=lambda r: r["episode_index"]):
            tasks = row.get("tasks") or []
            if not tasks:
                raise LeRobotError(f"{self.root}: episode {row['episode_index']} has no task string to caption it")
            index = int(row["episode_index"])
            success = outcomes.get(index, row.get("success"))
            episodes.append(LeRobotEpisode(index, str(tasks[0]), int(row["length"]),
                                           None if success is None else bool(success),
                                           int(row["dataset_from_index"]), row))  # fmt: skip
        return episodes

    def _outcomes(self, rows: list[dict[str, Any]]) -> dict[int, bool]:
        """Per episode: `next.success` at any frame, when the data files have that column."""
        if SUCCESS_COLUMN not in self.features:
            return {}
        outcomes: dict[int, bool] = {}
        for path in self._data_files(rows):
            table = self._parquet(path, ["episode_index", SUCCESS_COLUMN]).to_pydict()
            for episode, value in zip(table["episode_index"], table[SUCCESS_COLUMN], strict=True):
                flag = bool(value[0] if isinstance(value, list) else value)
                outcomes[int(episode)] = outcomes.get(int(episode), False) or flag
        return outcomes

    def _data_files(self, rows: list[dict[str, Any]]) -> list[pathlib.Path]:
        pairs = sorted({(int(r["data/chunk_index"]), int(r["data/file_index"])) for r in rows})
        return [self.root / self.info["data_path"].format(chunk_index=c, file_index=f) for c, f in pairs]

    def camera(self, name: str | None) -> str:
        """`name`, checked, or the dataset's first camera."""
        if not self.cameras:
            raise LeRobotError(f"{self.root} has no camera (no feature of dtype video or image)")
        if name is None:
            return self.cameras[0]
        if name not in self.cameras:
            raise LeRobotError(f"{self.root} has no camera {name!r}; it has {', '.join(self.cameras)}")
        return name

    def frame_indices(self, episode: LeRobotEpisode) -> np.ndarray:
        """(T,) the frame_index of each of its frames, in order."""
        return np.arange(episode.length, dtype=np.int64)

    def frames(self, episode: LeRobotEpisode, camera: str) -> np.ndarray:
        """Its frames from `camera`: (T, H, W, 3) uint8, as decoded."""
        if self.features[camera]["dtype"] == "image":
            return self._image_frames(episode, camera)
        row = episode.row
        path = self.root / self.info["video_path"].format(video_key=camera, chunk_index=row[f"videos/{camera}/chunk_index"],
                                                           file_index=row[f"videos/{camera}/file_index"])  # fmt: skip
        start = float(row[f"videos/{camera}/from_timestamp"])
        frames = decode_span(path, start, episode.length, self.fps)
        if len(frames) != episode.length:
            raise LeRobotError(f"{path}: episode {episode.index} has {episode.length} frames from {start:.3f} s, "
                               f"the video {len(frames)}")  # fmt: skip
        return frames

    def _image_frames(self, episode: LeRobotEpisode, camera: str) -> np.ndarray:
        from PIL import Image

        path = self._data_files([episode.row])[0]
        table = self._parquet(path, ["episode_index", "frame_index", camera]).to_pydict()
        images = sorted((f, img) for e, f, img in zip(table["episode_index"], table["frame_index"], table[camera],
                                                      strict=True) if e == episode.index)  # fmt: skip
        return np.stack([np.asarray(Image.open(io.BytesIO(img["bytes"])).convert("RGB")) for _, img in images])


def decode_span(path: pathlib.Path, start: float, count: int, fps: float) -> np.ndarray:
    """`count` frames of the video at `path` from time `start` on: (count, H, W, 3) uint8.

    Seeks to the keyframe before `start` and decodes forward, keeping the frames whose time is
    at or after `start` (half a frame of tolerance, as LeRobot's own decoder allows)."""
    if not path.is_file():
        raise LeRobotError(f"{path}: missing video file")
    tolerance = 0.5 / fps
    frames = []
    with _open_video(path) as container:
        stream = container.streams.video[0]
        container.seek(max(0, int((start - tolerance) / stream.time_base)), stream=stream, backward=True)
        for frame in container.decode(stream):
            if frame.time is None or frame.time < start - tolerance:
                continue
            frames.append(frame.to_ndarray(format="rgb24"))  # (H, W, 3)
            if len(frames) == count:
                break
    return np.stack(frames) if frames else np.zeros((0, 0, 0, 3), np.uint8)


def _open_video(path: pathlib.Path):
    import av

    try:
        return av.open(str(path))
    except av.error.FFmpegError as err:
        raise LeRobotError(f"{path}: not a readable video: {err}") from err
