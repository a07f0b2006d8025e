"""Rendering, then torch's Triton, in one process: no crash in any order (sim/llvm_order.py).

Each order runs in a fresh subprocess, as a user's script would: the crash is in the process's
shared libraries, so it cannot be undone within one. Without the fix, "render, then an Adam
step" exits 139 (SIGSEGV) here."""

import os
import subprocess
import sys

import pytest

from vlc_client.sim.llvm_order import triton_library

RENDER = """
from vlc_client.render_spec import RenderSpec
from vlc_client.reward_env import metaworld_camera
from vlc_client.sim.env import make_env
env = make_env("reach-v3")
env.reset()
assert metaworld_camera(env, RenderSpec())().shape == (96, 96, 3)
"""
ADAM_STEP = """
import torch
p = torch.nn.Parameter(torch.zeros(3))
opt = torch.optim.Adam([p])
p.grad = torch.ones(3)
opt.step()
"""
ORDERS = {
    "render, then an Adam step": RENDER + ADAM_STEP,
    "render, then import triton": RENDER + "import triton\n",
    "import torch, render, then an Adam step": "import torch\n" + RENDER + ADAM_STEP,
}


def run(script: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "egl"}
    return subprocess.run([sys.executable, "-c", script + "print('done')"], capture_output=True, text=True,
                          timeout=240, env=env)  # fmt: skip


@pytest.mark.skipif(triton_library() is None, reason="no Triton installed: nothing to crash")
@pytest.mark.parametrize(
    "order",
    [
        "render, then an Adam step",
        pytest.param("render, then import triton", marks=pytest.mark.slow),
        pytest.param("import torch, render, then an Adam step", marks=pytest.mark.slow),
    ],
)
def test_no_order_of_rendering_and_triton_crashes(order):
    done = run(ORDERS[order])
    assert done.returncode == 0 and done.stdout.strip().endswith("done"), (done.returncode, done.stderr[-2000:])


def test_the_late_case_is_named_and_left_alone():
    """Mesa's LLVM already loaded (another renderer first): the loader warns and loads nothing."""
    script = """
import logging
import mujoco
from vlc_client.sim import llvm_order
model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>")
renderer = mujoco.Renderer(model, 16, 16)  # not the project's: Mesa comes first
logging.basicConfig()
if llvm_order.triton_library() is not None and llvm_order.llvm_libraries_loaded():
    assert llvm_order.load_triton_first() == "late"
renderer.close()
"""
    done = run(script)
    assert done.returncode == 0, done.stderr[-2000:]
    if triton_library() is not None:
        assert "Mesa's LLVM" in done.stderr
