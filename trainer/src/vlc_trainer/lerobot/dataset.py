"""A LeRobot dataset directory (format v3.0), read with pyarrow and PyAV: no LeRobot needed.

    DIR/meta/info.json                           fps, features, the data and video path templates
    DIR/meta/tasks.parquet                       task string -> task_index
    DIR/meta/episodes/chunk-*/file-*.parquet     one row per episode: its tasks, length, rows, video span
    DIR/data/chunk-*/file-*.parquet              one row per frame: index, episode_index, frame_index, ...
    DIR/videos/<camera>/chunk-*/file-*.mp4       several episodes per file, one after another in time

An episode's caption is the task string of its first frame (its `task_index`; an episode's list
of tasks in meta/episodes is unordered); its outcome is `next.success` at any of its frames when
the dataset has that column (LeRobot's convention for the env's success flag), else an episode
column `success`, else unknown (None). Cameras are the features of dtype video (or image, PNG
bytes in the data files).
"""

from __future__ import annotations

import dataclasses
import io
import json
import pathlib
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

CODEBASE_VERSION = "v3.0"
SUCCESS_COLUMN = "next.success"
IMAGE_PREFIX = "observation.images."  # a camera's feature key: IMAGE_PREFIX + its name
# Per-episode columns vlc-export adds beside LeRobot's own, so an import of an export gives back
# the episodes' ids, policies and task names (LeRobot keeps only the caption).
VLC_ID, VLC_POLICY, VLC_TASK = "vlc/id", "vlc/policy", "vlc/task"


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
        missing = [key for key in ("fps", "features", "data_path") if key not in self.info]
        if missing:
            raise LeRobotError(f"{path} lacks {', '.join(missing)}: not a LeRobot v3.0 info.json")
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
        tasks = self._task_strings()
        first_task, outcomes = self._scan_frames(rows)
        episodes = []
        for row in sorted(rows, key=lambda r: r["episode_index"]):
            index = int(row["episode_index"])
            task = tasks.get(first_task.get(index, -1)) or next(iter(row.get("tasks") or []), None)
            if not task:
                raise LeRobotError(f"{self.root}: episode {index} has no task string to caption it")
            success = outcomes.get(index, row.get("success"))
            episodes.append(LeRobotEpisode(index, str(task), int(row["length"]),
                                           None if success is None else bool(success),
                                           int(row["dataset_from_index"]), row))  # fmt: skip
        return episodes

    def _task_strings(self) -> dict[int, str]:
        """task_index -> task string (meta/tasks.parquet: the strings are its pandas index)."""
        path = self.root / "meta" / "tasks.parquet"
        if not path.is_file():
            return {}
        table = self._parquet(path).to_pydict()
        names = table.get("task") or table.get("__index_level_0__") or []
        return dict(zip(table.get("task_index", []), names, strict=False))

    def _scan_frames(self, rows: list[dict[str, Any]]) -> tuple[dict[int, int], dict[int, bool]]:
        """Per episode: the task_index of its first frame, and `next.success` at any frame (when
        the data files have that column)."""
        columns = ["episode_index", "frame_index", "task_index"]
        has_success = SUCCESS_COLUMN in self.features
        first_task: dict[int, int] = {}
        outcomes: dict[int, bool] = {}
        for path in self._data_files(rows):
            table = self._parquet(path, columns + ([SUCCESS_COLUMN] if has_success else [])).to_pydict()
            for i, (episode, frame) in enumerate(zip(table["episode_index"], table["frame_index"], strict=True)):
                if frame == 0:
                    first_task[int(episode)] = int(table["task_index"][i])
                if has_success:
                    value = table[SUCCESS_COLUMN][i]
                    flag = bool(value[0] if isinstance(value, list) else value)
                    outcomes[int(episode)] = outcomes.get(int(episode), False) or flag
        return first_task, outcomes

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

    def frames(self, episode: LeRobotEpisode, camera: str, fit: Fit | None = None) -> np.ndarray:
        """Its frames from `camera`: (T, H, W, 3) uint8, as decoded, or each passed through `fit`
        as it is decoded (so a long high-resolution episode is never held whole)."""
        fit = fit or (lambda frame: frame)
        if episode.length < 1:
            raise LeRobotError(f"{self.root}: episode {episode.index} has no frames")
        if self.features[camera]["dtype"] == "image":
            return np.stack([fit(f) for f in self._image_frames(episode, camera)])
        row = episode.row
        path = self.root / self.info["video_path"].format(video_key=camera, chunk_index=row[f"videos/{camera}/chunk_index"],
                                                           file_index=row[f"videos/{camera}/file_index"])  # fmt: skip
        start, stop = float(row[f"videos/{camera}/from_timestamp"]), float(row[f"videos/{camera}/to_timestamp"])
        frames = decode_span(path, start, stop, episode.length, self.fps, fit)
        if len(frames) != episode.length:
            raise LeRobotError(f"{path}: episode {episode.index} has {episode.length} frames in "
                               f"[{start:.3f}, {stop:.3f}) s, the video {len(frames)}")  # fmt: skip
        return np.stack(frames)

    def column(self, episode: LeRobotEpisode, name: str) -> np.ndarray:
        """Its values of data column `name`, in frame order: (T, ...)."""
        import pyarrow.parquet as pq

        path = self._data_files([episode.row])[0]
        try:
            table = pq.read_table(path, columns=["frame_index", name],
                                  filters=[("episode_index", "==", episode.index)]).to_pydict()  # fmt: skip
        except (OSError, ValueError) as err:
            raise LeRobotError(f"unreadable {path}: {err}") from err
        order = np.argsort(table["frame_index"])
        return np.asarray(table[name])[order]

    def _image_frames(self, episode: LeRobotEpisode, camera: str) -> Iterator[np.ndarray]:
        import pyarrow.parquet as pq
        from PIL import Image

        path = self._data_files([episode.row])[0]
        try:  # only this episode's rows
            table = pq.read_table(path, columns=["frame_index", camera],
                                  filters=[("episode_index", "==", episode.index)]).to_pydict()  # fmt: skip
        except (OSError, ValueError) as err:
            raise LeRobotError(f"unreadable {path}: {err}") from err
        for _, image in sorted(zip(table["frame_index"], table[camera], strict=True), key=lambda pair: pair[0]):
            yield np.asarray(Image.open(io.BytesIO(image["bytes"])).convert("RGB"))  # (H, W, 3)


Fit = Callable[[np.ndarray], np.ndarray]


def decode_span(path: pathlib.Path, start: float, stop: float, count: int, fps: float, fit: Fit) -> list[np.ndarray]:
    """At most `count` frames of the video at `path` with times in [start, stop), each through `fit`.

    Seeks to the keyframe before `start` and decodes forward; a frame counts when its time is
    within half a frame of the span (so rounding in the stored times never drops or adds one)."""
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
            if frame.time >= stop - tolerance or len(frames) == count:
                break  # the next episode's frames
            frames.append(fit(frame.to_ndarray(format="rgb24")))  # (H, W, 3)
    return frames


def _open_video(path: pathlib.Path):
    import av

    try:
        return av.open(str(path))
    except av.error.FFmpegError as err:
        raise LeRobotError(f"{path}: not a readable video: {err}") from err
