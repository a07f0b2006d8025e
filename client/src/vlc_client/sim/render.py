"""Offscreen rendering of a MuJoCo scene, the one path for datagen and actors alike.

What is rendered is a `RenderSpec` (vlc_client.render_spec, re-exported here), the spec a
dataset manifest and a checkpoint record, so that the critic sees at RL time what it saw in
training.
"""

from __future__ import annotations

import atexit
import weakref

import mujoco
import numpy as np

from vlc_client.render_spec import RECORDED, RenderSpec
from vlc_client.sim.llvm_order import load_triton_first

__all__ = ["FrameRenderer", "RenderSpec"]

# Renderers not closed yet. A GL context freed while the interpreter tears its modules down
# (a script that never closed its env) fails in EGL and prints tracebacks, so they are closed
# at exit, by a hook registered after the first context exists: after mujoco.egl's own hook,
# which terminates the EGL display and so must run after this one (atexit runs last-in first).
_open_renderers: weakref.WeakSet = weakref.WeakSet()
_exit_hook = False


def _close_open_renderers() -> None:
    for renderer in list(_open_renderers):
        renderer.close()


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
        global _exit_hook
        _open_renderers.add(self)
        if not _exit_hook:
            atexit.register(_close_open_renderers)
            _exit_hook = True

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """The current frame of `data`, right side up."""
        self._renderer.update_scene(data, camera=self.spec.camera)
        frame = self._renderer.render()  # (H, W, 3) uint8, a fresh array
        if self.spec.rotate_180:
            frame = np.ascontiguousarray(frame[::-1, ::-1])
        return frame

    def close(self) -> None:
        _open_renderers.discard(self)
        self._renderer.close()

    def __enter__(self) -> FrameRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
