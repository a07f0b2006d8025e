"""A vlc-datagen dataset written as a LeRobot dataset (format v3.0), the layout LeRobot's own
writer produces (compared with one it wrote: tests/trainer/lerobot/test_export.py).

Per frame: the camera's picture (one AV1 mp4 for all episodes, as LeRobot encodes by default),
`observation.state` (the hand's position), `action` (the one taken at that frame's step),
`next.reward` (Meta-World's dense reward) and `next.success`, with LeRobot's bookkeeping
columns, and meta/stats.json (min, max, mean, std, count per feature; no per-episode stats).
LeRobot's frames are evenly spaced, at Meta-World's 80 Hz over the dataset's frame stride: the
frames of the stride's steps are kept (vlc-datagen stores short episodes at a finer stride),
and an episode's last frame, its outcome, always, though its step may fall between two (then
it stands up to one env step, 12.5 ms, late). info.json also keeps the render spec under
"vlc", for a critic to know the camera these frames came from.
"""

from __future__ import annotations

import fractions
import json
import os
import pathlib
import shutil
from typing import Any

import numpy as np

from vlc_trainer.data import Dataset
from vlc_trainer.lerobot.dataset import CODEBASE_VERSION, IMAGE_PREFIX, SUCCESS_COLUMN, VLC_ID, VLC_POLICY, VLC_TASK

METAWORLD_HZ = 80  # env steps per second: frame_skip 5 x 2.5 ms
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
CODECS = {"av1": "libsvtav1", "h264": "libx264"}


def export(
    data: Dataset, out: pathlib.Path, codec: str = "av1", crf: int = 30, progress: bool = True
) -> dict[str, Any]:
    """Write every episode of `data` to `out` (a new directory, complete or absent: it is built
    aside and moved in place); `crf` is the encoder's quality (lower: closer to the renders,
    larger; 30 is LeRobot's default). Returns a summary."""
    import av
    import pyarrow as pa
    import pyarrow.parquet as pq
    from tqdm import tqdm

    if codec not in CODECS:
        raise ValueError(f"unknown codec {codec!r}; choose one of {sorted(CODECS)}")
    if out.exists():
        raise ValueError(f"{out} exists: the export writes a new directory (remove it to export again)")
    render, stride = data.render, int(data.info["frame_stride"])
    fps = METAWORLD_HZ / stride
    camera = f"{IMAGE_PREFIX}{render.camera}"
    records = list(data)
    tasks = sorted({r.caption for r in records})
    tmp = out.with_name(f".{out.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    video_path = tmp / VIDEO_PATH.format(video_key=camera, chunk_index=0, file_index=0)
    video_path.parent.mkdir(parents=True)
    image_stats = ImageStats()
    rows: dict[str, list] = {k: [] for k in ("observation.state", "action", "next.reward", SUCCESS_COLUMN, "timestamp",
                                             "frame_index", "episode_index", "index", "task_index")}  # fmt: skip
    episodes: list[dict[str, Any]] = []
    with av.open(str(video_path), "w") as container:
        stream = container.add_stream(CODECS[codec], rate=fractions.Fraction(METAWORLD_HZ, stride),
                                      options={"crf": str(crf), "g": "2"})  # fmt: skip
        stream.width, stream.height, stream.pix_fmt = render.width, render.height, "yuv420p"
        for e, record in enumerate(tqdm(records, desc="vlc-datagen lerobot", unit="ep", disable=not progress)):
            episode = data.load(record)
            first, start_s = len(rows["index"]), len(rows["index"]) / fps
            kept = evenly_spaced(episode.frame_steps, stride)
            for i, (frame, step) in enumerate(zip(episode.frames[kept], episode.frame_steps[kept], strict=True)):
                for packet in stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
                    container.mux(packet)
                image_stats.add(frame)
                act = min(int(step), len(episode.actions) - 1)  # the last frame shows the end state: its last action
                rows["observation.state"].append(episode.states["mocap_pos"][step].reshape(3).astype(np.float32))
                rows["action"].append(episode.actions[act].astype(np.float32))
                rows["next.reward"].append(float(episode.rewards[act]))
                rows[SUCCESS_COLUMN].append(bool(episode.success[step]))
                rows["timestamp"].append(i / fps)
                rows["frame_index"].append(i)
                rows["episode_index"].append(e)
                rows["index"].append(first + i)
                rows["task_index"].append(tasks.index(record.caption))
            n = len(kept)
            episodes.append({"episode_index": e, "tasks": [record.caption], "length": n, "data/chunk_index": 0,
                             "data/file_index": 0, "dataset_from_index": first, "dataset_to_index": first + n,
                             f"videos/{camera}/chunk_index": 0, f"videos/{camera}/file_index": 0,
                             f"videos/{camera}/from_timestamp": start_s, f"videos/{camera}/to_timestamp": start_s + n / fps,
                             "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
                             VLC_ID: record.id, VLC_POLICY: record.policy, VLC_TASK: record.task})  # fmt: skip
        for packet in stream.encode():
            container.mux(packet)
    write(pq, data_table(pa, rows), tmp / DATA_PATH.format(chunk_index=0, file_index=0))
    write(pq, pa.Table.from_pylist(episodes), tmp / "meta/episodes/chunk-000/file-000.parquet")
    write(pq, tasks_table(pa, tasks), tmp / "meta/tasks.parquet")
    total = len(rows["index"])
    info = {"codebase_version": CODEBASE_VERSION, "robot_type": "metaworld-sawyer", "total_episodes": len(records),
            "total_frames": total, "total_tasks": len(tasks), "chunks_size": 1000, "data_files_size_in_mb": 100,
            "video_files_size_in_mb": 200, "fps": fps, "splits": {"train": f"0:{len(records)}"},
            "data_path": DATA_PATH, "video_path": VIDEO_PATH, "features": features(camera, render, fps, codec),
            "vlc": {"render": render.to_dict(), "frame_stride": stride, "source": str(data.root)}}  # fmt: skip
    (tmp / "meta/info.json").write_text(json.dumps(info, indent=4))
    (tmp / "meta/stats.json").write_text(json.dumps({camera: image_stats.result(), **numeric_stats(rows)}, indent=1))
    os.replace(tmp, out)
    return {"out": str(out), "episodes": len(records), "frames": total, "tasks": len(tasks), "fps": fps,
            "video_bytes": (out / video_path.relative_to(tmp)).stat().st_size}  # fmt: skip


def evenly_spaced(steps: np.ndarray, stride: int) -> np.ndarray:
    """Indices of the frames at multiples of `stride` steps, and the last frame always."""
    kept = [i for i, step in enumerate(steps) if step % stride == 0]
    if kept[-1] != len(steps) - 1:
        kept.append(len(steps) - 1)
    return np.array(kept)


class ImageStats:
    """Per channel, over every exported frame, in [0, 1]: LeRobot's (3, 1, 1) image statistics."""

    def __init__(self) -> None:
        self.sum, self.squares, self.count = np.zeros(3), np.zeros(3), 0
        self.min, self.max = np.full(3, np.inf), np.full(3, -np.inf)

    def add(self, frame: np.ndarray) -> None:
        x = frame.reshape(-1, 3) / 255.0  # (H * W, 3)
        self.sum += x.sum(0)
        self.squares += (x * x).sum(0)
        self.count += len(x)
        self.min, self.max = np.minimum(self.min, x.min(0)), np.maximum(self.max, x.max(0))

    def result(self) -> dict[str, Any]:
        mean = self.sum / self.count
        std = np.sqrt(np.maximum(self.squares / self.count - mean**2, 0))

        def shaped(v: np.ndarray) -> list:
            return v.reshape(3, 1, 1).tolist()

        return {"min": shaped(self.min), "max": shaped(self.max), "mean": shaped(mean), "std": shaped(std),
                "count": [self.count]}  # fmt: skip


def numeric_stats(rows: dict[str, list]) -> dict[str, Any]:
    stats = {}
    for name, values in rows.items():
        x = np.asarray(values, dtype=np.float64).reshape(len(values), -1)  # (N, D)
        stats[name] = {"min": x.min(0).tolist(), "max": x.max(0).tolist(), "mean": x.mean(0).tolist(),
                       "std": x.std(0).tolist(), "count": [len(x)]}  # fmt: skip
    return stats


def features(camera: str, render, fps: float, codec: str) -> dict[str, Any]:
    def scalar(dtype: str) -> dict[str, Any]:
        return {"dtype": dtype, "shape": [1], "names": None}

    return {
        camera: {
            "dtype": "video",
            "shape": [render.height, render.width, 3],
            "names": ["height", "width", "channels"],
            "info": {
                "video.height": render.height,
                "video.width": render.width,
                "video.codec": codec,
                "video.pix_fmt": "yuv420p",
                "video.is_depth_map": False,
                "video.fps": fps,
                "video.channels": 3,
                "has_audio": False,
            },
        },  # fmt: skip
        "observation.state": {"dtype": "float32", "shape": [3], "names": ["x", "y", "z"]},
        "action": {"dtype": "float32", "shape": [4], "names": ["dx", "dy", "dz", "grip"]},
        "next.reward": scalar("float32"),
        SUCCESS_COLUMN: scalar("bool"),
        "timestamp": scalar("float32"),
        "frame_index": scalar("int64"),
        "episode_index": scalar("int64"),
        "index": scalar("int64"),
        "task_index": scalar("int64"),
    }


def data_table(pa, rows: dict[str, list]):
    columns = {
        "observation.state": pa.array(rows["observation.state"], type=pa.list_(pa.float32(), 3)),
        "action": pa.array(rows["action"], type=pa.list_(pa.float32(), 4)),
        "next.reward": pa.array(rows["next.reward"], type=pa.float32()),
        SUCCESS_COLUMN: pa.array(rows[SUCCESS_COLUMN], type=pa.bool_()),
        "timestamp": pa.array(rows["timestamp"], type=pa.float32()),
        **{k: pa.array(rows[k], type=pa.int64()) for k in ("frame_index", "episode_index", "index", "task_index")},
    }
    return pa.table(columns)


def tasks_table(pa, tasks: list[str]):
    """task -> task_index, with the task strings as the pandas index, as LeRobot writes (and reads) it."""
    pandas = {"index_columns": ["__index_level_0__"],
              "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "str",
                                  "metadata": {"encoding": "UTF-8"}}],
              "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
                           "numpy_type": "int64", "metadata": None},
                          {"name": None, "field_name": "__index_level_0__", "pandas_type": "object",
                           "numpy_type": "str", "metadata": None}],
              "attributes": {}, "creator": {"library": "pyarrow", "version": pa.__version__}}  # fmt: skip
    table = pa.table({"task_index": pa.array(range(len(tasks)), type=pa.int64()),
                      "__index_level_0__": pa.array(tasks, type=pa.large_string())})  # fmt: skip
    return table.replace_schema_metadata({"pandas": json.dumps(pandas)})


def write(pq, table, path: pathlib.Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)
