"""A video fitted to the frames a critic was trained on: centre-cropped to its aspect, resized.

The critic only knows its own camera at its own size (the render spec in its checkpoint).
Frames of another size are centre-cropped to the spec's aspect ratio and resized with
Pillow's antialiased filter; what cannot be fixed is said: a crop that cuts much of the
picture, an upscaled (blurry) video, and a recorded camera other than the critic's.
"""

from __future__ import annotations

import numpy as np

CROP_WARN = 0.10  # warn when a crop removes more than this fraction of the width or height


def fit_frames(
    frames: np.ndarray, width: int, height: int, camera: str | None = None, expected_camera: str | None = None
) -> tuple[np.ndarray, list[str]]:
    """`frames` (T, H, W, 3) -> (T, height, width, 3), and the warnings the fit deserves."""
    from PIL import Image

    notes: list[str] = []
    if camera and expected_camera and camera != expected_camera:
        notes.append(f"the video was recorded by camera {camera!r}; the critic was trained on {expected_camera!r}: "
                     "its scores may mean little")  # fmt: skip
    t, h, w, _ = frames.shape
    if (h, w) == (height, width):
        return frames, notes
    crop_h, crop_w = (h, round(h * width / height)) if w * height > h * width else (round(w * height / width), w)
    cut = max(1 - crop_h / h, 1 - crop_w / w)
    if cut > CROP_WARN:
        notes.append(f"the video is {w}x{h}; centre-cropping it to the critic's {width}:{height} aspect cuts "
                     f"{cut:.0%} of the picture: is this the camera the critic was trained on?")  # fmt: skip
    if crop_h < height or crop_w < width:
        notes.append(f"the video ({w}x{h}) is smaller than the critic's {width}x{height} frames: upscaled, blurry")
    top, left = (h - crop_h) // 2, (w - crop_w) // 2
    fitted = np.empty((t, height, width, 3), dtype=np.uint8)
    for i, frame in enumerate(frames[:, top : top + crop_h, left : left + crop_w]):  # (crop_h, crop_w, 3)
        fitted[i] = np.asarray(Image.fromarray(frame).resize((width, height), Image.Resampling.LANCZOS))
    return fitted, notes


class FrameFit:
    """`fit_frames` one frame at a time (as a video is decoded, so it is never held whole at its
    own size); `notes` holds the warnings of the last frame (they are the same for every frame)."""

    def __init__(self, width: int, height: int) -> None:
        self.width, self.height, self.notes = width, height, []

    def __call__(self, frame: np.ndarray) -> np.ndarray:
        fitted, self.notes = fit_frames(frame[None], self.width, self.height)  # (1, height, width, 3)
        return fitted[0]
