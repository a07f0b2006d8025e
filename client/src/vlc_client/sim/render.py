"""Offscreen rendering of a MuJoCo scene, the one path for datagen and actors alike.

What is rendered is a `RenderSpec` (vlc_client.render_spec, re-exported here), the spec a
dataset manifest and a checkpoint record, so that the critic sees at RL time what it saw in
training.
"""

from __future__ import annotations

import mujoco
import numpy as np

from vlc_client.render_spec import RECORDED, RenderSpec
from vlc_client.sim.llvm_order import load_triton_first

__all__ = ["FrameRenderer", "RenderSpec"]


class FrameRenderer:
    """Renders upright (H, W, 3) uint8 frames of one MuJoCo model with a fixed RenderSpec.

    Holds a GL context: close it (or use `with`) when done.
    """

    def __init__(self, model: mujoco.MjModel, spec: RenderSpec) -> None:
        if spec.camera == RECORDED:
            raise ValueError("this render spec's frames were recorded outside Meta-World (a critic trained on a "
                             "LeRobot dataset): there is no camera to render them with")  # fmt: skip
        self.spec = spec
        # The offscreen buffer must be at least as large as the frame.
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, spec.width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, spec.height)
        model.vis.quality.offsamples = spec.multisample  # read when the GL context is made, just below
        load_triton_first()  # before Mesa's LLVM enters the process with the context (llvm_order.py)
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
