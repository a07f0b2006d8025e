import numpy as np
import pytest

from vlc_client.codec import decode_rgb8, encode_rgb8


def test_rgb8_round_trip():
    frame = np.random.default_rng(0).integers(0, 256, (5, 7, 3), dtype=np.uint8)
    image = encode_rgb8(frame)
    assert (image.height, image.width, image.step, len(image.data)) == (5, 7, 21, 105)
    np.testing.assert_array_equal(decode_rgb8(image), frame)


def test_padded_rows_are_unpadded():
    frame = np.arange(2 * 2 * 3, dtype=np.uint8).reshape(2, 2, 3)
    image = encode_rgb8(frame)
    rows = frame.reshape(2, 6)
    image.step, image.data = 8, b"".join(row.tobytes() + b"\0\0" for row in rows)
    np.testing.assert_array_equal(decode_rgb8(image), frame)


def test_bad_images_are_named():
    image = encode_rgb8(np.zeros((4, 4, 3), np.uint8))
    image.data = image.data[:-1]
    with pytest.raises(ValueError, match="needs 48 bytes, got 47"):
        decode_rgb8(image)
    image.encoding = "bgr8"
    with pytest.raises(ValueError, match="unsupported image encoding 'bgr8'"):
        decode_rgb8(image)
    with pytest.raises(ValueError, match="uint8"):
        encode_rgb8(np.zeros((4, 4, 3), np.float32))
