"""A LeRobot dataset as a vlc dataset, so vlc-features, vlc-train and vlc-eval read it.

`open_dataset(DIR)` takes either kind of directory. A LeRobot one is imported once into
DIR/vlc/import-<camera>-<size>px/ (an ordinary vlc dataset, resumable episode by episode, and
marked complete only when every episode is in; an incomplete one is finished on the next read):
its frames from one camera, centre-cropped and resized to a square `size`, its task string as
the caption, its outcome as the success. Episodes whose outcome the dataset does not say are
left out (the loss needs to know successes from failures). A dataset exported by vlc-datagen
keeps its Meta-World task names, policies and render spec; any other is a "recorded" camera (a
critic trained on it scores such frames, no actor can render them) and its episodes' policy is
"lerobot", which vlc-train's `--negatives noisy` counts as a noisy failure (its actual policy
is unknown). An imported episode's env steps are its frames.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import re
import sys

import numpy as np

from vlc_client.render_spec import DEFAULT_SIZE, RECORDED, RenderSpec
from vlc_trainer.data import Dataset, DatasetError, DatasetWriter, EpisodeRecord, write_episode
from vlc_trainer.lerobot.dataset import (
    IMAGE_PREFIX,
    VLC_ID,
    VLC_POLICY,
    VLC_TASK,
    LeRobotDataset,
    LeRobotEpisode,
    is_lerobot_dataset,
)

IMPORTS = "vlc"
COMPLETE = "import-complete.json"  # {"episodes": N}: every one of the source's N episodes was considered
POLICY = "lerobot"


def open_dataset(root: str | pathlib.Path, camera: str | None = None, size: int | None = None,
                 progress: bool = False) -> Dataset:  # fmt: skip
    """The vlc dataset at `root`, or the import of the LeRobot dataset there (made if missing).
    With neither `camera` nor `size`, a single existing import is the one read."""
    root = pathlib.Path(root)
    if not is_lerobot_dataset(root):
        return Dataset(root)
    data = LeRobotDataset(root)
    if camera is None and size is None:
        existing = sorted((root / IMPORTS).glob("import-*/dataset.json"))
        if len(existing) > 1:
            names = ", ".join(str(p.parent) for p in existing)
            raise DatasetError(f"{root} has several imports ({names}): pass the one to read as --data")
        if existing:  # that import, finished if it was stopped or the dataset grew
            info = json.loads(existing[0].read_text())
            camera, size = info["camera_feature"], info["render"]["width"]
    return import_lerobot(data, camera, size, progress)


def import_lerobot(data: LeRobotDataset, camera: str | None = None, size: int | None = None,
                   progress: bool = False) -> Dataset:  # fmt: skip
    from tqdm import tqdm

    from vlc_trainer.score.fit import FrameFit

    exported = data.info.get("vlc", {})  # written by vlc-datagen --lerobot-out
    camera = data.camera(camera)
    spec = render_spec(data, camera, size)
    out = data.root / IMPORTS / f"import-{camera_name(camera)}-{spec.width}px"
    marker = out / COMPLETE
    if marker.is_file() and json.loads(marker.read_text()).get("episodes") == len(data):
        return Dataset(out)  # complete, and the source has no new episodes
    writer = DatasetWriter(out, {"render": spec.to_dict(), "frame_stride": 1, "camera_feature": camera,
                                 "created_by": f"vlc_trainer.lerobot.importer from {data.root}"})  # fmt: skip
    marker.unlink(missing_ok=True)
    unknown, warned = 0, set()
    fit = FrameFit(spec.width, spec.height)
    for episode in tqdm(data.episodes, desc="importing LeRobot episodes", unit="ep", disable=not progress):
        if episode.success is None:
            unknown += 1
            continue
        record = record_of(episode, camera, spec, exported)
        if writer.finished(record.id):
            continue
        frames = data.frames(episode, camera, fit)  # (T, S, S, 3), fitted as decoded
        for note in set(fit.notes) - warned:
            print(f"vlc import: warning: {note}", file=sys.stderr)
            warned.add(note)
        sha = write_episode(out / record.file, record, arrays_of(episode, frames, data))
        writer.append(dataclasses.replace(record, sha256=sha))
    if unknown:
        print(f"vlc import: left out {unknown} episode(s) of {data.root} whose outcome it does not record "
              "(no next.success column or success field)", file=sys.stderr)  # fmt: skip
    if not writer.records:
        raise DatasetError(f"{data.root}: no episode with a known outcome to import")
    marker.write_text(json.dumps({"episodes": len(data), "imported": len(writer.records), "unknown_outcome": unknown}))
    return Dataset(out)


def render_spec(data: LeRobotDataset, camera: str, size: int | None) -> RenderSpec:
    exported = data.info.get("vlc", {}).get("render")
    if exported is not None and camera.endswith("." + exported["camera"]) and size in (None, exported["width"]):
        return RenderSpec.from_dict(exported)  # Meta-World frames: the spec they were rendered with
    side = size or DEFAULT_SIZE
    return RenderSpec(camera=RECORDED, width=side, height=side)


def camera_name(feature: str) -> str:
    """A camera feature key as a folder name: observation.images.front -> front, other keys dotted -> dashed."""
    return feature.removeprefix(IMAGE_PREFIX) if feature.startswith(IMAGE_PREFIX) else feature.replace(".", "-")


def slug(task: str) -> str:
    """A task string as a task name: lower case words joined by dashes."""
    return re.sub(r"[^a-z0-9]+", "-", task.lower()).strip("-")[:64] or "task"


def record_of(episode: LeRobotEpisode, camera: str, spec: RenderSpec, exported: dict) -> EpisodeRecord:
    task = str(episode.row.get(VLC_TASK) or slug(episode.task))
    policy = str(episode.row.get(VLC_POLICY) or POLICY)
    T = episode.length - 1  # frame i shows step i: T steps between the first and the last
    return EpisodeRecord(
        id=f"{task}/{policy}-{episode.index:06d}", file=f"episodes/{task}/{policy}-{episode.index:06d}.npz",
        task=task, caption=episode.task, policy=policy, index=episode.index, success=bool(episode.success),
        length=T, first_success_step=None, n_frames=episode.length, frame_stride=1, camera=spec.camera,
        width=spec.width, height=spec.height, seed=0, scene_mt1_seed=0, scene_index=episode.index,
        source=str(episode.row.get(VLC_ID) or f"lerobot:{episode.index}"),
    )  # fmt: skip


def arrays_of(episode: LeRobotEpisode, frames: np.ndarray, data: LeRobotDataset) -> dict[str, np.ndarray]:
    """The arrays a vlc episode holds: the dataset's `next.reward` as the reward when it has one;
    what LeRobot does not give (actions of another shape, the simulator state) is zeros."""
    n, T = episode.length, episode.length - 1
    rewards = np.zeros(T, np.float32)
    if "next.reward" in data.features:
        rewards = data.column(episode, "next.reward").reshape(n)[:T].astype(np.float32)  # frame t's step reward
    success = np.zeros(T + 1, dtype=bool)
    success[-1] = bool(episode.success)  # the outcome, as the last step's flag
    return {"frames": frames, "frame_steps": np.arange(n, dtype=np.int32), "actions": np.zeros((T, 4), np.float32),
            "rewards": rewards, "success": success, "qpos": np.zeros((T + 1, 1), np.float32),
            "qvel": np.zeros((T + 1, 1), np.float32), "mocap_pos": np.zeros((T + 1, 1, 3), np.float32),
            "mocap_quat": np.zeros((T + 1, 1, 4), np.float32)}  # fmt: skip
