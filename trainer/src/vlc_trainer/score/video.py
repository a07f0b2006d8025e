"""A video from disk as uint8 frames: a video file, a folder of images, or a dataset episode.

Video files (mp4, webm, mkv, mov, avi) decode through PyAV (FFmpeg), GIFs through Pillow, both
behind imageio's one API; a folder's images are taken in natural name order (frame2 before
frame10); a dataset episode (`.npz` of `vlc-datagen` or `vlc-record`) brings its own caption
and camera, so a mismatch with the critic's camera can be named.
"""

from __future__ import annotations

import dataclasses
import pathlib
import re

import numpy as np

VIDEO_SUFFIXES = (".mp4", ".webm", ".mkv", ".mov", ".avi", ".m4v")
GIF_SUFFIXES = (".gif",)
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".webp")
EPISODE_SUFFIXES = (".npz",)


class VideoError(ValueError):
    """The input is not a video this reader can decode; the message names the file and why."""


@dataclasses.dataclass(frozen=True)
class Video:
    frames: np.ndarray  # (T, H, W, 3) uint8
    source: str  # what was read, in words
    caption: str | None = None  # a dataset episode's own caption
    camera: str | None = None  # a dataset episode's camera


def read_video(path: pathlib.Path) -> Video:
    """The frames at `path`; VideoError saying what is wrong with it."""
    if not path.exists():
        raise VideoError(f"{path} does not exist")
    if path.is_dir():
        return _read_folder(path)
    suffix = path.suffix.lower()
    if suffix in EPISODE_SUFFIXES:
        return _read_episode(path)
    if suffix in VIDEO_SUFFIXES + GIF_SUFFIXES + IMAGE_SUFFIXES:
        return _read_file(path, suffix)
    known = ", ".join(VIDEO_SUFFIXES + GIF_SUFFIXES + IMAGE_SUFFIXES + EPISODE_SUFFIXES)
    raise VideoError(f"{path}: unknown kind of file {suffix or '(no suffix)'!r}; vlc-score reads {known} or a folder")


def _read_file(path: pathlib.Path, suffix: str) -> Video:
    import imageio.v3 as iio

    plugin = "pyav" if suffix in VIDEO_SUFFIXES else "pillow"
    try:
        frames = iio.imread(path, plugin=plugin, index=None) if plugin == "pillow" else iio.imread(path, plugin=plugin)
    except Exception as err:  # PyAV and Pillow raise many kinds for a damaged file
        raise VideoError(f"cannot decode {path} ({type(err).__name__}: {err})") from None
    frames = np.asarray(frames)
    if frames.ndim in (2, 3) and suffix in IMAGE_SUFFIXES:
        frames = frames[None]  # one still image: a video of one frame
    return Video(_as_rgb(frames, path), f"{path} ({suffix[1:]})")


def _read_folder(path: pathlib.Path) -> Video:
    from PIL import Image, UnidentifiedImageError

    files = sorted((p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES), key=_natural)
    if not files:
        raise VideoError(f"{path} holds no images ({', '.join(IMAGE_SUFFIXES)})")
    frames = []
    for file in files:
        try:
            with Image.open(file) as image:
                frames.append(np.asarray(image.convert("RGB")))  # (H, W, 3)
        except (UnidentifiedImageError, OSError) as err:
            raise VideoError(f"cannot decode {file} ({err})") from None
    if len({f.shape for f in frames}) > 1:
        raise VideoError(f"the images in {path} differ in size ({sorted({f.shape[:2] for f in frames})})")
    return Video(np.stack(frames), f"{path} ({len(files)} images)")


def _read_episode(path: pathlib.Path) -> Video:
    from vlc_trainer.data.episode import DatasetError, read_episode

    try:
        episode = read_episode(path)
    except DatasetError as err:
        raise VideoError(str(err)) from None
    record = episode.record
    return Video(episode.frames, f"{path} (episode {record.id}, {record.policy}, success={record.success})",
                 caption=record.caption, camera=record.camera)  # fmt: skip


def _as_rgb(frames: np.ndarray, path: pathlib.Path) -> np.ndarray:
    """(T, H, W, 3) uint8 from what a reader gave: grey, RGB or RGBA, any integer depth."""
    if frames.ndim == 3:  # (T, H, W) grey
        frames = frames[..., None]
    if frames.ndim != 4 or frames.shape[-1] not in (1, 3, 4) or 0 in frames.shape:
        raise VideoError(f"{path} decoded to an array of shape {frames.shape}, not frames")
    if np.issubdtype(frames.dtype, np.floating):  # 0..1
        frames = (np.clip(frames, 0.0, 1.0) * 255).round().astype(np.uint8)
    elif frames.dtype != np.uint8:
        frames = (frames.astype(np.float64) * 255 / np.iinfo(frames.dtype).max).round().astype(np.uint8)
    if frames.shape[-1] == 1:
        frames = np.repeat(frames, 3, axis=-1)
    return np.ascontiguousarray(frames[..., :3])  # (T, H, W, 3), alpha dropped


def _natural(path: pathlib.Path) -> list:
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", path.name)]
