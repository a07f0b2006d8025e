"""Offscreen rendering of a MuJoCo scene, the one path for datagen and actors alike.

`RenderSpec` is what a dataset manifest and a checkpoint record, so that the critic sees at
RL time what it saw in training. Shadows and reflections are off by default: on this
project's CPU machines they cost about 5x per frame (BENCHMARKS.md) and carry nothing a
reward needs.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import mujoco
import numpy as np

# Meta-World's corner cameras look at the table upside down in MuJoCo's image convention
# (table on top; checked by eye for each camera at 96 px, see BENCHMARKS.md); a 180° turn
# gives the upright view, as the official VLC code does. The others render upright.
CAMERA_ROTATE_180: dict[str, bool] = {
    "corner": True,
    "corner2": True,
    "corner3": True,
    "corner4": True,
    "topview": False,
    "behindGripper": False,
    "gripperPOV": False,
}
CAMERAS: tuple[str, ...] = tuple(CAMERA_ROTATE_180)
MIN_SIZE, MAX_SIZE = 16, 1024


@dataclasses.dataclass(frozen=True)
class RenderSpec:
    """How frames are rendered; recorded with every dataset and checkpoint."""

    camera: str = "corner"
    """Meta-World camera: corner, corner2, corner3, corner4, topview, behindGripper, gripperPOV."""
    width: int = 96
    """Frame width in pixels (16-1024)."""
    height: int = 96
    """Frame height in pixels (16-1024)."""
    shadows: bool = False
    """MuJoCo shadows (about 5x slower on the CPU)."""
    reflections: bool = False
    """MuJoCo reflections."""

    def __post_init__(self) -> None:
        if self.camera not in CAMERA_ROTATE_180:
            raise ValueError(f"unknown camera {self.camera!r}; choose one of {', '.join(CAMERAS)}")
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not MIN_SIZE <= value <= MAX_SIZE:
                raise ValueError(f"bad resolution: {name}={value!r}, expected an integer in {MIN_SIZE}-{MAX_SIZE}")

    @property
    def rotate_180(self) -> bool:
        return CAMERA_ROTATE_180[self.camera]

    def to_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "rotate_180": self.rotate_180}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RenderSpec:
        fields = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in fields})


class FrameRenderer:
    """Renders upright (H, W, 3) uint8 frames of one MuJoCo model with a fixed RenderSpec.

    Holds a GL context: close it (or use `with`) when done.
    """

    def __init__(self, model: mujoco.MjModel, spec: RenderSpec) -> None:
        self.spec = spec
        # The offscreen buffer must be at least as large as the frame.
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, spec.width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, spec.height)
        self._renderer = mujoco.Renderer(model, height=spec.height, width=spec.width)
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = spec.shadows
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = spec.reflections

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """The current frame of `data`, right side up."""
        self._renderer.update_scene(data, camera=self.spec.camera)
        frame = self._renderer.render()  # (H, W, 3) uint8, a fresh array
        if self.spec.rotate_180:
            frame = np.ascontiguousarray(frame[::-1, ::-1])
        return frame

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self) -> FrameRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
