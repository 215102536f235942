"""Small ROS bags for the tests, written with ``rosbags``' own writers (nothing committed).

:class:`Bag` writes ROS1 (``.bag``) or ROS2 (sqlite3 folder, MCAP folder) bags; the message
builders cover what the bag tests need: images in any raw encoding, ``CameraInfo``,
``PoseStamped``, ``PoseWithCovarianceStamped``, ``Odometry`` and ``TFMessage``.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore

BASE = 1_700_000_000 * 10**9
"""The bags' start time (ns)."""


class Bag:
    """A bag writer: ``with Bag(path, "ros1" | "sqlite3" | "mcap") as b: b.write(...)``."""

    def __init__(self, path, kind: str = "ros1", compression: str | None = None, chunk: int = 0):
        self.path, self.kind = Path(path), kind
        self.compression, self.chunk = compression, chunk
        self.store = get_typestore(Stores.ROS1_NOETIC if kind == "ros1" else Stores.ROS2_HUMBLE)
        if "tf2_msgs/msg/TFMessage" not in self.store.types:
            from rosbags.typesys import get_types_from_msg

            text = "geometry_msgs/TransformStamped[] transforms"
            self.store.register(get_types_from_msg(text, "tf2_msgs/msg/TFMessage"))
        self.t = self.store.types
        self.conns: dict[str, object] = {}

    def __enter__(self):
        if self.kind == "ros1":
            from rosbags.rosbag1 import Writer

            self.w = Writer(self.path)
            if self.compression:
                self.w.set_compression(getattr(Writer.CompressionFormat, self.compression.upper()))
            if self.chunk:
                self.w.chunk_threshold = self.chunk
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer

            plugin = StoragePlugin.MCAP if self.kind == "mcap" else StoragePlugin.SQLITE3
            self.w = Writer(self.path, version=9, storage_plugin=plugin)
        self.w.open()
        return self

    def __exit__(self, *exc):
        self.w.close()

    def write(self, topic: str, msgtype: str, ns: int, msg) -> None:
        if topic not in self.conns:
            self.conns[topic] = self.w.add_connection(topic, msgtype, typestore=self.store)
        if self.kind == "ros1":
            raw = self.store.serialize_ros1(msg, msgtype)
        else:
            raw = self.store.serialize_cdr(msg, msgtype)
        self.w.write(self.conns[topic], int(ns), raw)

    # messages -------------------------------------------------------------------------------

    def header(self, ns: int, frame: str = "map"):
        stamp = self.t["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
        if self.kind == "ros1":
            return self.t["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame)
        return self.t["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def image(self, ns: int, data: np.ndarray, encoding: str, width: int, height: int, step: int):
        return self.t["sensor_msgs/msg/Image"](
            header=self.header(ns, "camera"),
            height=height,
            width=width,
            encoding=encoding,
            is_bigendian=0,
            step=step,
            data=np.ascontiguousarray(data, dtype=np.uint8).reshape(-1),
        )

    def rgb_image(self, ns: int, rgb: np.ndarray):
        h, w = rgb.shape[:2]
        return self.image(ns, rgb, "rgb8", w, h, 3 * w)

    def camera_info(self, ns: int, width: int, height: int, fx: float, cx: float):
        k = np.array([fx, 0, cx, 0, fx, (height - 1) / 2, 0, 0, 1], dtype=float)
        roi = self.t["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        mats = dict(d=np.zeros(5), k=k, r=np.eye(3).ravel(), p=np.zeros(12))
        if self.kind == "ros1":  # ROS1 spells the matrices D, K, R, P
            mats = {key.upper(): v for key, v in mats.items()}
        kw = dict(height=height, width=width, distortion_model="plumb_bob")
        kw |= mats | dict(binning_x=0, binning_y=0, roi=roi)
        return self.t["sensor_msgs/msg/CameraInfo"](header=self.header(ns, "camera"), **kw)

    def _pose(self, x, y, yaw):
        t = self.t
        return t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
            orientation=t["geometry_msgs/msg/Quaternion"](
                x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2))
            ),
        )

    def pose_stamped(self, ns, x, y, yaw):
        return self.t["geometry_msgs/msg/PoseStamped"](
            header=self.header(ns), pose=self._pose(x, y, yaw)
        )

    def pose_cov(self, ns, x, y, yaw):
        pc = self.t["geometry_msgs/msg/PoseWithCovariance"](
            pose=self._pose(x, y, yaw), covariance=np.zeros(36)
        )
        return self.t["geometry_msgs/msg/PoseWithCovarianceStamped"](
            header=self.header(ns), pose=pc
        )

    def odometry(self, ns, x, y, yaw):
        t = self.t
        vec = t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        return t["nav_msgs/msg/Odometry"](
            header=self.header(ns, "odom"),
            child_frame_id="base_link",
            pose=t["geometry_msgs/msg/PoseWithCovariance"](
                pose=self._pose(x, y, yaw), covariance=np.zeros(36)
            ),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](
                twist=t["geometry_msgs/msg/Twist"](linear=vec, angular=vec),
                covariance=np.zeros(36),
            ),
        )

    def tf(self, ns, edges):
        """``TFMessage`` of ``[(parent, child, x, y, z, yaw), ...]``."""
        t = self.t
        out = []
        for parent, child, x, y, z, yaw in edges:
            tr = t["geometry_msgs/msg/Transform"](
                translation=t["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z)),
                rotation=t["geometry_msgs/msg/Quaternion"](
                    x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2))
                ),
            )
            out.append(
                t["geometry_msgs/msg/TransformStamped"](
                    header=self.header(ns, parent), child_frame_id=child, transform=tr
                )
            )
        return t["tf2_msgs/msg/TFMessage"](transforms=out)


def mcap_file(folder: Path) -> Path:
    """The ``.mcap`` file inside a ROS2 MCAP bag folder."""
    return next(Path(folder).glob("*.mcap"))


def make_active(bag: Path, out: Path) -> Path:
    """What a killed ``rosbag record`` leaves: the records without the index, header index 0."""
    data = bytearray(Path(bag).read_bytes())
    magic = len(b"#ROSBAG V2.0\n")
    (hl,) = struct.unpack_from("<I", data, magic)
    hdr = bytes(data[magic + 4 : magic + 4 + hl])
    i, index_pos = 0, None
    while i < len(hdr):
        (n,) = struct.unpack_from("<I", hdr, i)
        name, _, value = hdr[i + 4 : i + 4 + n].partition(b"=")
        if name == b"index_pos":
            (index_pos,) = struct.unpack("<Q", value)
            struct.pack_into("<Q", data, magic + 4 + i + 4 + len(b"index_pos="), 0)
        i += 4 + n
    assert index_pos
    out.write_bytes(bytes(data[:index_pos]))
    return out
