"""The Meta-World env and offscreen renderer shared by datagen and the actors.

One render path for both, so the critic sees at RL time exactly what it saw in training.
Importing this package selects EGL for MuJoCo unless MUJOCO_GL is already set, and registers
the Gymnasium ids `vlc/<task>` (sim/registration.py).
"""

import os

# MuJoCo reads these when it is first imported: headless EGL unless the user chose otherwise.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

from vlc_client.sim.registration import register_envs  # noqa: E402
from vlc_client.tasks import (  # noqa: E402
    MW10,
    MW40,
    MW50,
    TASK_SETS,
    caption_of,
    resolve_tasks,
)

register_envs()  # gymnasium.make("vlc/<task>"): sim/registration.py

__all__ = ["MW10", "MW40", "MW50", "TASK_SETS", "caption_of", "resolve_tasks"]
