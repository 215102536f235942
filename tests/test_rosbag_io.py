"""Bag round trip: write small ROS1 and ROS2 bags with ``rosbags`` and read them back."""

from __future__ import annotations

import numpy as np
import pytest

from perception.camera import PinholeCamera
from perception.io import (
    align_poses,
    image_from_msg,
    iter_bag,
    load_camera_yaml,
    read_bag,
    yaw_from_quaternion,
)

pytest.importorskip("rosbags")

from rosbags.typesys import Stores, get_typestore  # noqa: E402

W, H = 8, 6


def _frames(n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [rng.integers(0, 256, (H, W, 3), dtype=np.uint8) for _ in range(n)]


def _msgs(ts, store):
    t = store.types
    Time = t["builtin_interfaces/msg/Time"]
    Header = t["std_msgs/msg/Header"]

    ros1 = "seq" in Header.__dataclass_fields__

    def header(ns: int, frame: str = "map"):
        stamp = Time(sec=ns // 10**9, nanosec=ns % 10**9)
        if ros1:
            return Header(seq=0, stamp=stamp, frame_id=frame)
        return Header(stamp=stamp, frame_id=frame)

    def image(ns, rgb, encoding="rgb8"):
        data = rgb[..., ::-1] if encoding == "bgr8" else rgb
        return t["sensor_msgs/msg/Image"](
            header=header(ns),
            height=H,
            width=W,
            encoding=encoding,
            is_bigendian=0,
            step=W * 3,
            data=np.ascontiguousarray(data).reshape(-1),
        )

    def quat(yaw):
        return t["geometry_msgs/msg/Quaternion"](
            x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2))
        )

    def pose(x, y, yaw):
        return t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
            orientation=quat(yaw),
        )

    def pose_stamped(ns, x, y, yaw):
        return t["geometry_msgs/msg/PoseStamped"](header=header(ns), pose=pose(x, y, yaw))

    def odometry(ns, x, y, yaw):
        cov = np.zeros(36)
        Twist = t["geometry_msgs/msg/Twist"]
        Vec = t["geometry_msgs/msg/Vector3"]
        return t["nav_msgs/msg/Odometry"](
            header=header(ns, "odom"),
            child_frame_id="base_link",
            pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose(x, y, yaw), covariance=cov),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](
                twist=Twist(linear=Vec(x=0.0, y=0.0, z=0.0), angular=Vec(x=0.0, y=0.0, z=0.0)),
                covariance=cov,
            ),
        )

    def info(ns):
        RoI = t["sensor_msgs/msg/RegionOfInterest"]
        return t["sensor_msgs/msg/CameraInfo"](
            header=header(ns),
            height=H,
            width=W,
            distortion_model="plumb_bob",
            d=np.zeros(5),
            k=np.array([5.0, 0, 3.5, 0, 6.0, 2.5, 0, 0, 1]),
            r=np.eye(3).ravel(),
            p=np.zeros(12),
            binning_x=0,
            binning_y=0,
            roi=RoI(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
        )

    return image, pose_stamped, odometry, info


def _write_ros2(path, frames, pose_kind="pose", compressed=False):
    from rosbags.rosbag2 import Writer

    store = get_typestore(Stores.ROS2_HUMBLE)
    image, pose_stamped, odometry, info = _msgs(None, store)
    with Writer(path, version=9) as w:
        ptype = "geometry_msgs/msg/PoseStamped" if pose_kind == "pose" else "nav_msgs/msg/Odometry"
        itype = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
        ci = w.add_connection("/camera/image", itype, typestore=store)
        cp = w.add_connection("/robot/pose", ptype, typestore=store)
        cc = w.add_connection("/camera/info", "sensor_msgs/msg/CameraInfo", typestore=store)
        base = 1_700_000_000 * 10**9
        w.write(cc, base, store.serialize_cdr(info(base), "sensor_msgs/msg/CameraInfo"))
        # poses at 10 Hz over 1 s: x = t, y = 2 t, yaw = 0.5 t
        for k in range(11):
            ns = base + k * 100_000_000
            tt = k / 10
            msg = (pose_stamped if pose_kind == "pose" else odometry)(ns, tt, 2 * tt, 0.5 * tt)
            w.write(cp, ns, store.serialize_cdr(msg, ptype))
        # images at 0.05, 0.25, ..., and one far outside the pose span
        for k, rgb in enumerate(frames):
            ns = base + 50_000_000 + k * 200_000_000
            if k == len(frames) - 1:
                ns = base + 5 * 10**9
            if compressed:
                import cv2

                ok, buf = cv2.imencode(".png", rgb[..., ::-1])
                assert ok
                Time = store.types["builtin_interfaces/msg/Time"]
                hdr = store.types["std_msgs/msg/Header"](
                    stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="cam"
                )
                msg = store.types["sensor_msgs/msg/CompressedImage"](
                    header=hdr, format="png", data=buf.reshape(-1)
                )
            else:
                msg = image(ns, rgb, "bgr8" if k % 2 else "rgb8")
            w.write(ci, ns, store.serialize_cdr(msg, itype))


@pytest.mark.parametrize("pose_kind,compressed", [("pose", False), ("odom", True)])
def test_ros2_round_trip(tmp_path, pose_kind, compressed):
    frames = _frames(4)
    bag = tmp_path / "bag2"
    _write_ros2(bag, frames, pose_kind, compressed)
    stream = read_bag(bag, mount_height=1.0, pitch=0.1)
    assert len(stream) == 3 and stream.dropped == 1
    for k in range(3):
        np.testing.assert_array_equal(stream.images[k], frames[k])
        tt = 0.05 + 0.2 * k
        np.testing.assert_allclose(stream.poses[k], [tt, 2 * tt, 0.5 * tt], atol=1e-9)
    cam = stream.camera
    assert isinstance(cam, PinholeCamera)
    assert (cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy) == (W, H, 5.0, 6.0, 3.5, 2.5)
    assert cam.mount_height == 1.0 and cam.pitch == 0.1
    pairs = list(iter_bag(bag))
    assert len(pairs) == 3 and pairs[0][0].shape == (H, W, 3) and pairs[0][1].shape == (3,)
    with pytest.raises(ValueError, match="no image topic"):
        read_bag(bag, image_topic="/nope")


def test_ros1_round_trip(tmp_path):
    from rosbags.rosbag1 import Writer

    store = get_typestore(Stores.ROS1_NOETIC)
    frames = _frames(3)
    image, _, odometry, _ = _msgs(None, store)
    path = tmp_path / "run.bag"
    base = 1_700_000_000 * 10**9
    with Writer(path) as w:
        ci = w.add_connection("/cam", "sensor_msgs/msg/Image", typestore=store)
        co = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=store)
        for k in range(6):
            ns = base + k * 100_000_000
            msg = odometry(ns, k * 0.1, 0.0, np.pi - 0.05 + 0.02 * k)  # wraps past pi
            w.write(co, ns, store.serialize_ros1(msg, "nav_msgs/msg/Odometry"))
        for k, rgb in enumerate(frames):
            ns = base + 150_000_000 + k * 100_000_000
            w.write(ci, ns, store.serialize_ros1(image(ns, rgb), "sensor_msgs/msg/Image"))
    stream = read_bag(path)
    assert len(stream) == 3 and stream.camera is None
    np.testing.assert_array_equal(stream.images, np.stack(frames))
    # yaw interpolates along the short arc across +-pi
    yaw = np.pi - 0.05 + 0.02 * (1.5 + np.arange(3))
    want = (yaw + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(stream.poses[:, 2], want, atol=1e-9)
    np.testing.assert_allclose(stream.poses[:, 0], 0.15 + 0.1 * np.arange(3), atol=1e-9)


def test_align_poses_and_helpers(tmp_path):
    p, ok = align_poses([0.5, 3.0], [0.0, 1.0], [[0, 0, 0], [1, 0, 0]], max_gap=0.6)
    assert ok.tolist() == [True, False]
    np.testing.assert_allclose(p[0], [0.5, 0, 0])
    assert yaw_from_quaternion(0, 0, np.sin(0.4), np.cos(0.4)) == pytest.approx(0.8)
    y = tmp_path / "cam.yaml"
    y.write_text(
        "image_width: 640\nimage_height: 480\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
        "  data: [500, 0, 319.5, 0, 510, 239.5, 0, 0, 1]\nmount_height: 1.1\npitch_deg: 10\n"
    )
    cam = load_camera_yaml(y)
    assert (cam.width, cam.fx, cam.fy, cam.cy) == (640, 500.0, 510.0, 239.5)
    assert cam.mount_height == 1.1 and cam.pitch == pytest.approx(np.deg2rad(10))
    y.write_text("width: 10\nheight: 8\nfx: 5\n")
    with pytest.raises(ValueError, match="missing field 'fy'"):
        load_camera_yaml(y)
    with pytest.raises(FileNotFoundError):
        load_camera_yaml(tmp_path / "none.yaml")
    with pytest.raises(FileNotFoundError):
        read_bag(tmp_path / "none.bag")

    class Msg:
        encoding, height, width, step, is_bigendian = "mono8", 2, 3, 3, 0
        data = np.arange(6, dtype=np.uint8)

    img = image_from_msg(Msg(), "sensor_msgs/Image")
    assert img.shape == (2, 3, 3) and img[1, 2, 0] == 5
    Msg.encoding = "32FC1"
    with pytest.raises(ValueError, match="unsupported image encoding '32FC1'"):
        image_from_msg(Msg(), "sensor_msgs/msg/Image")


def test_camera_yaml_mistakes_are_named(tmp_path):
    """A misspelt mounting key left the default mounting in place (the ground projection then
    silently wrong), 'pitch: 15' meant degrees but read as 15 radians, and a text value was a
    bare 'could not convert string to float'."""
    y = tmp_path / "cam.yaml"
    base = "width: 10\nheight: 8\nfx: 5\nfy: 5\ncx: 4.5\ncy: 3.5\n"
    y.write_text(base + "mount_height: 0.8\npitch: 0.26\n")
    assert load_camera_yaml(y).pitch == 0.26
    for extra, words in [
        ("mount_heigth: 0.8\n", "unknown field 'mount_heigth': did you mean 'mount_height'"),
        ("pitch_degs: 15\n", "did you mean 'pitch_deg'"),
        ("pitch: 15\n", r"'pitch: 15' is in radians \(859 degrees\); for degrees write 'pitch_deg"),
        ("yaw: 90\n", "'yaw: 90' is in radians"),
        ("pitch: 0.2\npitch_deg: 12\n", "give 'pitch' .radians. or 'pitch_deg', not both"),
        ("mount_height: high\n", "field 'mount_height' must be a number, got 'high'"),
    ]:
        y.write_text(base + extra)
        with pytest.raises(ValueError, match=words):
            load_camera_yaml(y)
    # keys of a ROS calibration file and keys close to no camera field pass
    y.write_text(base + "camera_name: front\ndistortion_model: plumb_bob\nnotes: left rig\n")
    assert load_camera_yaml(y).width == 10
