import os

# Headless rendering for every test that touches MuJoCo; set before anything imports it.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
