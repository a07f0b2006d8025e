"""Frames <-> `Image` messages. Raw rgb8 only in the core; compressed encodings come later."""

from __future__ import annotations

import numpy as np

from vlc_client.proto import Image

RGB8 = "rgb8"


def encode_rgb8(frame: np.ndarray) -> Image:
    """A (H, W, 3) uint8 frame as a tightly packed rgb8 Image."""
    if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
        raise ValueError(f"expected a (H, W, 3) uint8 frame, got {frame.dtype} {frame.shape}")
    height, width, _ = frame.shape
    data = np.ascontiguousarray(frame).tobytes()
    return Image(height=height, width=width, encoding=RGB8, step=width * 3, data=data)


def decode_rgb8(image: Image) -> np.ndarray:
    """The (H, W, 3) uint8 frame of an rgb8 Image; ValueError naming what does not add up."""
    if image.encoding != RGB8:
        raise ValueError(f"unsupported image encoding {image.encoding!r}; this decoder takes 'rgb8'")
    if image.height == 0 or image.width == 0:
        raise ValueError(f"empty image size {image.height}x{image.width}")
    row = image.step or image.width * 3
    if row < image.width * 3:
        raise ValueError(f"row step {row} is shorter than width*3 = {image.width * 3}")
    if len(image.data) != row * image.height:
        raise ValueError(
            f"rgb8 {image.height}x{image.width} with step {row} needs {row * image.height} bytes, got {len(image.data)}"
        )
    rows = np.frombuffer(image.data, dtype=np.uint8).reshape(image.height, row)
    return rows[:, : image.width * 3].reshape(image.height, image.width, 3)
