"""Image encodings of real cameras: packed YUV 4:2:2 (usb_cam), Bayer mosaics, grey (§9.6)."""

from __future__ import annotations

import numpy as np
import pytest

from perception.bags import image_from_msg, open_bag

pytest.importorskip("rosbags")

from bag_writers import BASE, Bag  # noqa: E402


class Msg:
    def __init__(self, data, encoding, width, height, step, big=0):
        self.data, self.encoding, self.width, self.height = data, encoding, width, height
        self.step, self.is_bigendian = step, big


def _yuv_reference(y, u, v):
    """BT.601 video range, YUV -> RGB (the conversion of cv_bridge and OpenCV)."""
    c, d, e = y - 16.0, u - 128.0, v - 128.0
    rgb = np.stack(
        [1.164 * c + 1.596 * e, 1.164 * c - 0.392 * d - 0.813 * e, 1.164 * c + 2.017 * d]
    )
    return np.clip(rgb, 0, 255)


@pytest.mark.parametrize("encoding", ["yuv422", "uyvy", "yuyv", "yuv422_yuy2"])
def test_packed_yuv422(encoding):
    rng = np.random.default_rng(1)
    h, w = 3, 8
    y = rng.integers(40, 220, (h, w)).astype(float)
    u = rng.integers(80, 180, (h, w // 2)).astype(float)
    v = rng.integers(80, 180, (h, w // 2)).astype(float)
    packed = np.zeros((h, w, 2), dtype=np.uint8)  # two bytes per pixel
    uyvy = encoding in ("yuv422", "uyvy")
    chroma = np.stack([u, v], axis=-1).reshape(h, w)  # U0 V0 U1 V1 ... one per pixel
    packed[..., 0 if uyvy else 1] = chroma
    packed[..., 1 if uyvy else 0] = y
    step = 2 * w + 4  # row padding must be skipped
    data = np.zeros((h, step), dtype=np.uint8)
    data[:, : 2 * w] = packed.reshape(h, 2 * w)
    img = image_from_msg(Msg(data.ravel(), encoding, w, h, step), "sensor_msgs/msg/Image")
    assert img.shape == (h, w, 3) and img.dtype == np.uint8
    uu, vv = np.repeat(u, 2, axis=1), np.repeat(v, 2, axis=1)
    want = np.moveaxis(_yuv_reference(y, uu, vv), 0, -1)
    np.testing.assert_allclose(img, want, atol=2.5)


@pytest.mark.parametrize("pattern", ["rggb", "bggr", "gbrg", "grbg"])
def test_bayer_mosaics(pattern):
    colour = np.array([200, 90, 30], dtype=np.uint8)
    h, w = 8, 10
    where = {"r": 0, "g": 1, "b": 2}
    mosaic = np.zeros((h, w), dtype=np.uint8)
    for (dy, dx), ch in zip([(0, 0), (0, 1), (1, 0), (1, 1)], pattern, strict=True):
        mosaic[dy::2, dx::2] = colour[where[ch]]
    img = image_from_msg(Msg(mosaic.ravel(), f"bayer_{pattern}8", w, h, w), "sensor_msgs/Image")
    inner = img[2:-2, 2:-2].reshape(-1, 3)
    np.testing.assert_allclose(inner, np.broadcast_to(colour, inner.shape), atol=1)
    # 16-bit: the same mosaic scaled by 257
    m16 = (mosaic.astype("<u2") * 257).view(np.uint8)
    img16 = image_from_msg(Msg(m16.ravel(), f"bayer_{pattern}16", w, h, 2 * w), "sensor_msgs/Image")
    np.testing.assert_array_equal(img16, img)


def test_grey_short_and_unknown():
    grey = np.arange(12, dtype=np.uint8)
    img = image_from_msg(Msg(grey, "mono8", 4, 3, 4), "sensor_msgs/Image")
    assert (img[..., 0] == img[..., 2]).all() and img[2, 3, 1] == 11
    with pytest.raises(ValueError, match="too short for 4x3 rgb8"):
        image_from_msg(Msg(grey, "rgb8", 4, 3, 12), "sensor_msgs/Image")
    with pytest.raises(ValueError, match="unsupported image encoding '32FC1'.*yuv422"):
        image_from_msg(Msg(grey, "32FC1", 4, 3, 16), "sensor_msgs/Image")


def test_usb_cam_bag_in_yuv422(tmp_path):
    """A ROS1 bag from usb_cam (yuv422) reads into RGB frames like the direct decode."""
    rng = np.random.default_rng(2)
    h, w = 6, 8
    raw = [rng.integers(16, 235, (h, 2 * w), dtype=np.uint8) for _ in range(4)]
    path = tmp_path / "usb_cam.bag"
    with Bag(path, "ros1") as b:
        for k, data in enumerate(raw):
            ns = BASE + k * 10**8
            b.write(
                "/usb_cam/image_raw",
                "sensor_msgs/msg/Image",
                ns,
                b.image(ns, data, "yuv422", w, h, 2 * w),
            )
            b.write("/odom", "nav_msgs/msg/Odometry", ns, b.odometry(ns, 0.1 * k, 0.0, 0.0))
    src = open_bag(path)
    assert src.encoding == "yuv422" and src.pose_source == "topic /odom (nav_msgs/msg/Odometry)"
    frames = list(src.frames())
    assert len(frames) == 4
    for f, data in zip(frames, raw, strict=True):
        want = image_from_msg(Msg(data.ravel(), "yuv422", w, h, 2 * w), "sensor_msgs/Image")
        np.testing.assert_array_equal(f.image, want)
