"""Real offscreen rendering (EGL) at tiny sizes."""

import numpy as np
import pytest

from vlc_client.sim.env import Scene, SceneBank, bare_env, reset_to_scene
from vlc_client.sim.render import FrameRenderer, RenderSpec


@pytest.fixture(scope="module")
def env():
    env = bare_env("reach-v3")
    reset_to_scene(env, SceneBank(), Scene.numbered("reach-v3", 0, 0))
    yield env
    env.close()


def render(env, spec):
    with FrameRenderer(env.model, spec) as renderer:
        return renderer.render(env.data)


def wood_fraction(frame):
    r, g, b = (frame[..., i].astype(int) for i in range(3))
    return ((r > g + 15) & (g > b + 5) & (r > 60) & (r < 200)).mean()


def test_frame_shape_and_resolution(env):
    frame = render(env, RenderSpec(width=40, height=24))
    assert frame.shape == (24, 40, 3) and frame.dtype == np.uint8 and frame.std() > 10


@pytest.mark.parametrize("camera", ["corner", "corner2", "corner3", "corner4", "behindGripper"])
def test_frames_are_right_side_up(env, camera):
    # Upright, the wooden table top fills more of the lower half than of the upper half.
    # Without the 180° turn the corner cameras show it on top.
    frame = render(env, RenderSpec(camera, 32, 32))
    assert wood_fraction(frame[16:]) > wood_fraction(frame[:16]), camera


def test_shadow_flag_changes_the_frame(env):
    plain = render(env, RenderSpec(width=32, height=32))
    shaded = render(env, RenderSpec(width=32, height=32, shadows=True))
    assert not np.array_equal(plain, shaded)


def test_the_default_multisampling_is_the_scenes_own_and_zero_turns_it_off():
    import mujoco

    fresh = bare_env("reach-v3")  # a model no FrameRenderer has touched
    try:
        reset_to_scene(fresh, SceneBank(), Scene.numbered("reach-v3", 0, 0))
        assert fresh.model.vis.quality.offsamples == 4  # what every shipped dataset was rendered with
        with mujoco.Renderer(fresh.model, height=32, width=32) as plain:  # MuJoCo's own, spec flags
            plain.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            plain.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
            plain.update_scene(fresh.data, camera="corner")
            own = plain.render()[::-1, ::-1]
        assert np.array_equal(render(fresh, RenderSpec(width=32, height=32)), own)
        aliased = render(fresh, RenderSpec(width=32, height=32, multisample=0))
        assert not np.array_equal(aliased, own) and np.abs(aliased.astype(int) - own).mean() < 10  # edges only
        assert np.array_equal(render(fresh, RenderSpec(width=32, height=32)), own)  # and back to 4
    finally:
        fresh.close()


def test_large_frames_grow_the_offscreen_buffer(env):
    assert render(env, RenderSpec(width=800, height=700)).shape == (700, 800, 3)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"camera": "side"}, "unknown camera 'side'"),
        ({"width": 8}, "bad resolution: width=8"),
        ({"height": 4096}, "height=4096"),
    ],
)
def test_bad_render_specs_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        RenderSpec(**kwargs)


def test_spec_round_trips_through_its_record():
    spec = RenderSpec("corner2", 64, 48, shadows=True)
    record = spec.to_dict()
    assert record["rotate_180"] is True and RenderSpec.from_dict(record) == spec


def test_a_recorded_spec_is_refused_by_the_renderer():
    from vlc_client.render_spec import RECORDED
    from vlc_client.sim.env import make_env

    spec = RenderSpec(camera=RECORDED, width=32, height=32)  # a critic trained on a LeRobot dataset's frames
    assert not spec.rotate_180
    with pytest.raises(ValueError, match="recorded outside Meta-World"):
        FrameRenderer(make_env("reach-v3").unwrapped.model, spec)
