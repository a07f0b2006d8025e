"""Reading videos, image folders and episodes, and fitting them to the critic's frames."""

import imageio.v3 as iio
import numpy as np
import pytest
from PIL import Image

from vlc_trainer.score.fit import fit_frames
from vlc_trainer.score.video import VideoError, read_video


def frames(n=5, h=48, w=64):
    return np.random.default_rng(0).integers(0, 256, (n, h, w, 3), dtype=np.uint8)


def test_a_folder_of_images_is_read_in_natural_order(tmp_path):
    video = frames(12)
    for i, frame in enumerate(video):
        Image.fromarray(frame).save(tmp_path / f"frame{i}.png")  # frame10 must come after frame9
    np.testing.assert_array_equal(read_video(tmp_path).frames, video)


def test_a_gif_and_a_webm_decode_to_rgb_frames(tmp_path):
    iio.imwrite(tmp_path / "a.gif", frames(), plugin="pillow")
    iio.imwrite(tmp_path / "a.webm", frames(h=64), plugin="pyav", codec="libvpx-vp9", fps=10)
    assert read_video(tmp_path / "a.gif").frames.shape == (5, 48, 64, 3)
    assert read_video(tmp_path / "a.webm").frames.shape == (5, 64, 64, 3)


def test_unknown_and_empty_inputs_are_named(tmp_path):
    (tmp_path / "notes.txt").write_text("hi")
    with pytest.raises(VideoError, match="unknown kind of file '.txt'"):
        read_video(tmp_path / "notes.txt")
    (tmp_path / "empty").mkdir()
    with pytest.raises(VideoError, match="holds no images"):
        read_video(tmp_path / "empty")


def test_fitting_crops_to_the_aspect_resizes_and_warns_when_the_picture_obviously_differs():
    fitted, notes = fit_frames(frames(h=48, w=64), 32, 32)
    assert fitted.shape == (5, 32, 32, 3) and any("cuts 25%" in n for n in notes)
    same, notes = fit_frames(frames(h=32, w=32), 32, 32)
    assert notes == [] and same.shape == (5, 32, 32, 3)
    _, notes = fit_frames(frames(h=16, w=16), 32, 32, camera="topview", expected_camera="corner")
    assert any("upscaled" in n for n in notes) and any("camera 'topview'" in n for n in notes)
