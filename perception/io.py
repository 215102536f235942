"""Robot logs: camera images and poses from ROS1 / ROS2 bags, camera intrinsics (SPEC 9.6).

Bags are read with the ``rosbags`` package (``rosbags.highlevel.AnyReader``), which needs no
ROS install and reads ROS1 ``.bag`` files and ROS2 bag folders alike. Supported messages:

* images: ``sensor_msgs/Image`` (``rgb8``, ``bgr8``, ``rgba8``, ``bgra8``, ``mono8``,
  ``mono16``) and ``sensor_msgs/CompressedImage`` (any format OpenCV decodes);
* poses: ``geometry_msgs/PoseStamped`` and ``nav_msgs/Odometry``, reduced to the planar
  pose ``(x, y, yaw)`` of :mod:`perception.camera` (yaw from the quaternion);
* intrinsics: ``sensor_msgs/CameraInfo`` (its ``k`` matrix), or a YAML file in the ROS
  ``camera_calibration`` format (``image_width``, ``image_height``, ``camera_matrix``) or
  with plain ``width``, ``height``, ``fx``, ``fy``, ``cx``, ``cy`` keys.

Each image is paired with the robot pose at its time stamp (the header stamp, or the bag's
receive time when the header has none), linearly interpolated between the two nearest pose
messages (yaw along the shorter arc). Images farther than ``max_gap`` seconds from any pose,
or outside the span of the pose messages, are dropped and counted.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from perception.camera import PinholeCamera

__all__ = [
    "BagStream",
    "IMAGE_TYPES",
    "POSE_TYPES",
    "CAMERA_INFO_TYPES",
    "align_poses",
    "camera_from_info",
    "image_from_msg",
    "iter_bag",
    "load_camera_yaml",
    "pose_from_msg",
    "read_bag",
    "yaw_from_quaternion",
]

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "nav_msgs/msg/Odometry")
CAMERA_INFO_TYPES = ("sensor_msgs/msg/CameraInfo",)


def _norm_type(msgtype: str) -> str:
    """``sensor_msgs/Image`` (ROS1) -> ``sensor_msgs/msg/Image`` (the rosbags name)."""
    parts = msgtype.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return msgtype


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Heading (rotation about ``z``) of a quaternion, in radians."""
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def image_from_msg(msg: Any, msgtype: str) -> np.ndarray:
    """Decode an image message into ``[h, w, 3]`` uint8 RGB.

    Args:
        msg: A deserialised ``sensor_msgs/Image`` or ``sensor_msgs/CompressedImage``.
        msgtype: Its type name.

    Returns:
        The RGB image (grey images are repeated over the three channels; 16-bit images are
        scaled to 8 bits).

    Raises:
        ValueError: On an unsupported encoding or an undecodable compressed image.
    """
    t = _norm_type(msgtype)
    if t == "sensor_msgs/msg/CompressedImage":
        import cv2

        buf = np.frombuffer(bytes(msg.data), dtype=np.uint8)
        bgr = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        if bgr is None:
            raise ValueError(f"cannot decode compressed image (format {msg.format!r})")
        return np.ascontiguousarray(bgr[..., ::-1])
    if t != "sensor_msgs/msg/Image":
        raise ValueError(f"not an image message type: {msgtype}")
    enc = str(msg.encoding).lower()
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    raw = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    channels = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1, "8uc1": 1, "8uc3": 3}
    if enc in channels:
        c = channels[enc]
        if raw.size < h * step or step < w * c:
            raise ValueError(f"image data too short for {w}x{h} {enc}")
        img = raw[: h * step].reshape(h, step)[:, : w * c].reshape(h, w, c)
        if c == 1:
            return np.repeat(img, 3, axis=2)
        if enc.startswith("bgr"):
            img = img[..., [2, 1, 0]]
        return np.ascontiguousarray(img[..., :3])
    if enc in ("mono16", "16uc1"):
        dt = ">u2" if int(msg.is_bigendian) else "<u2"
        img = raw[: h * step].reshape(h, step)[:, : 2 * w].copy().view(dt).reshape(h, w)
        img8 = (img.astype(np.float64) / 257.0 + 0.5).astype(np.uint8)
        return np.repeat(img8[..., None], 3, axis=2)
    raise ValueError(f"unsupported image encoding {msg.encoding!r}")


def pose_from_msg(msg: Any, msgtype: str) -> np.ndarray:
    """Planar pose ``[3]`` ``(x, y, yaw)`` of a ``PoseStamped`` or ``Odometry`` message."""
    t = _norm_type(msgtype)
    if t == "geometry_msgs/msg/PoseStamped":
        pose = msg.pose
    elif t == "nav_msgs/msg/Odometry":
        pose = msg.pose.pose
    else:
        raise ValueError(f"not a pose message type: {msgtype}")
    p, q = pose.position, pose.orientation
    return np.array([p.x, p.y, yaw_from_quaternion(q.x, q.y, q.z, q.w)], dtype=float)


def _stamp_ns(msg: Any, fallback: int) -> int:
    header = getattr(msg, "header", None)
    stamp = getattr(header, "stamp", None)
    if stamp is None:
        return int(fallback)
    sec = getattr(stamp, "sec", getattr(stamp, "secs", 0))
    nsec = getattr(stamp, "nanosec", getattr(stamp, "nsecs", 0))
    ns = int(sec) * 1_000_000_000 + int(nsec)
    return ns if ns > 0 else int(fallback)


def camera_from_info(msg: Any, **mount: float) -> PinholeCamera:
    """A :class:`~perception.camera.PinholeCamera` from a ``CameraInfo`` message.

    Args:
        msg: The deserialised ``sensor_msgs/CameraInfo`` (its ``k`` / ``K`` matrix).
        **mount: ``mount_height``, ``mount_x``, ``mount_y``, ``pitch``, ``yaw`` (the
            camera's mounting on the robot is not part of ``CameraInfo``).
    """
    k = np.asarray(getattr(msg, "k", getattr(msg, "K", None)), dtype=float).ravel()
    if k.size != 9:
        raise ValueError("CameraInfo has no 3x3 camera matrix k")
    return PinholeCamera(int(msg.width), int(msg.height), k[0], k[4], k[2], k[5], **mount)


def read_yaml_mapping(path: str | Path, expected: str) -> dict:
    """``yaml.safe_load`` of an existing file that must hold a mapping.

    Raises:
        ValueError: Naming the file when it is not valid YAML or not a mapping (``expected``
            says what the mapping is).
    """
    try:
        meta = yaml.safe_load(Path(path).read_text())
    except yaml.YAMLError as e:
        raise ValueError(f"{path}: not valid YAML ({str(e).splitlines()[0]})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: expected {expected}")
    return meta


def load_camera_yaml(path: str | Path, **mount: float) -> PinholeCamera:
    """Camera intrinsics (and optionally its mounting) from a YAML file.

    Accepted keys: the ROS ``camera_calibration`` format (``image_width``, ``image_height``,
    ``camera_matrix: {rows: 3, cols: 3, data: [...]}``), or ``width``, ``height``, ``fx``,
    ``fy``, ``cx``, ``cy``. Optional mounting keys ``mount_height``, ``mount_x``, ``mount_y``,
    ``pitch``, ``yaw`` (radians; or ``pitch_deg`` / ``yaw_deg``); keyword arguments
    override them.

    Raises:
        FileNotFoundError: When the file does not exist.
        ValueError: Naming the missing or malformed field.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"camera YAML not found: {p}")
    meta = read_yaml_mapping(p, "a mapping")
    try:
        if "camera_matrix" in meta:
            k = np.asarray(meta["camera_matrix"]["data"], dtype=float).ravel()
            if k.size != 9:
                raise ValueError
            w, h = int(meta["image_width"]), int(meta["image_height"])
            fx, fy, cx, cy = k[0], k[4], k[2], k[5]
        else:
            w, h = int(meta["width"]), int(meta["height"])
            fx, fy, cx, cy = (float(meta[key]) for key in ("fx", "fy", "cx", "cy"))
    except KeyError as e:
        raise ValueError(f"{p}: missing field {e.args[0]!r}") from None
    except (TypeError, ValueError):
        raise ValueError(f"{p}: malformed camera matrix or image size") from None
    m: dict[str, float] = {}
    for key in ("mount_height", "mount_x", "mount_y", "pitch", "yaw"):
        if key in meta:
            m[key] = float(meta[key])
        elif f"{key}_deg" in meta:
            m[key] = float(np.deg2rad(float(meta[f"{key}_deg"])))
    m.update(mount)
    return PinholeCamera(w, h, fx, fy, cx, cy, **m)


def align_poses(
    image_times: np.ndarray, pose_times: np.ndarray, poses: np.ndarray, max_gap: float = 0.2
) -> tuple[np.ndarray, np.ndarray]:
    """Robot pose at each image time: linear interpolation between pose messages.

    Args:
        image_times: ``[N]`` image times (seconds).
        pose_times: ``[P]`` pose times (seconds), ``P >= 1``.
        poses: ``[P, 3]`` poses ``(x, y, yaw)``.
        max_gap: An image is kept only when a pose lies within ``max_gap`` seconds of it and
            its time is inside ``[min(pose_times) - max_gap, max(pose_times) + max_gap]``.

    Returns:
        ``(poses [N, 3], ok [N] bool)``; rows with ``ok == False`` are NaN.
    """
    ti = np.asarray(image_times, dtype=float).ravel()
    tp = np.asarray(pose_times, dtype=float).ravel()
    ps = np.asarray(poses, dtype=float)
    if ps.ndim != 2 or ps.shape[1] != 3 or ps.shape[0] != tp.shape[0]:
        raise ValueError(f"poses must be [P={tp.shape[0]}, 3], got {ps.shape}")
    if tp.size == 0:
        raise ValueError("no pose messages")
    if not max_gap >= 0:
        raise ValueError(f"max_gap must be >= 0, got {max_gap}")
    order = np.argsort(tp, kind="stable")
    tp, ps = tp[order], ps[order]
    yaw = np.unwrap(ps[:, 2])
    x = np.interp(ti, tp, ps[:, 0])
    y = np.interp(ti, tp, ps[:, 1])
    th = np.interp(ti, tp, yaw)
    th = (th + np.pi) % (2 * np.pi) - np.pi
    j = np.clip(np.searchsorted(tp, ti), 0, tp.size - 1)
    nearest = np.minimum(np.abs(tp[j] - ti), np.abs(tp[np.maximum(j - 1, 0)] - ti))
    ok = (nearest <= max_gap) & (ti >= tp[0] - max_gap) & (ti <= tp[-1] + max_gap)
    out = np.stack([x, y, th], axis=1)
    out[~ok] = np.nan
    return out, ok


@dataclass(frozen=True, eq=False)
class BagStream:
    """Images and aligned poses read from a bag.

    Attributes:
        images: ``[N, h, w, 3]`` uint8 RGB frames that got a pose.
        poses: ``[N, 3]`` robot poses ``(x, y, yaw)`` at the frames' times.
        stamps: ``[N]`` int64 frame times (nanoseconds).
        camera: Intrinsics from the ``CameraInfo`` topic (mount from the reader's
            arguments), or None when the bag has none.
        image_topic: The image topic read.
        pose_topic: The pose topic read.
        dropped: Frames dropped for want of a pose within ``max_gap``.
    """

    images: np.ndarray
    poses: np.ndarray
    stamps: np.ndarray
    camera: PinholeCamera | None
    image_topic: str
    pose_topic: str
    dropped: int

    def __len__(self) -> int:
        return int(self.images.shape[0])

    def __iter__(self) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """``(image, pose)`` pairs."""
        return iter(zip(self.images, self.poses, strict=True))


def _pick(connections, types: Sequence[str], topic: str | None, what: str):
    cands = [c for c in connections if _norm_type(c.msgtype) in types]
    if topic is not None:
        sel = [c for c in cands if c.topic == topic]
        if not sel:
            have = sorted({c.topic for c in cands})
            raise ValueError(f"no {what} topic {topic!r} in the bag (found {have})")
        return sel
    topics = sorted({c.topic for c in cands})
    if len(topics) > 1:
        raise ValueError(f"the bag has several {what} topics {topics}: choose one")
    return cands


def read_bag(
    path: str | Path,
    image_topic: str | None = None,
    pose_topic: str | None = None,
    camera_info_topic: str | None = None,
    max_gap: float = 0.2,
    every: int = 1,
    max_frames: int | None = None,
    **mount: float,
) -> BagStream:
    """Read a ROS1 or ROS2 bag into time-aligned ``(image, pose)`` pairs (SPEC 9.6).

    Args:
        path: A ROS1 ``.bag`` file or a ROS2 bag folder.
        image_topic: Image topic (default: the only ``Image`` / ``CompressedImage`` topic).
        pose_topic: Pose topic (default: the only ``PoseStamped`` / ``Odometry`` topic).
        camera_info_topic: ``CameraInfo`` topic (default: the only one, if any).
        max_gap: Largest time (seconds) between a frame and the nearest pose.
        every: Keep every ``every``-th image message.
        max_frames: Stop after this many kept frames.
        **mount: Camera mounting for the ``CameraInfo`` camera (see
            :func:`camera_from_info`).

    Returns:
        The :class:`BagStream`.

    Raises:
        FileNotFoundError: When the bag does not exist.
        ValueError: On missing or ambiguous topics, or when no frame gets a pose.
    """
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"bag not found: {p}")
    if int(every) < 1:
        raise ValueError(f"every must be >= 1, got {every}")
    store = get_typestore(Stores.ROS2_HUMBLE)
    with AnyReader([p], default_typestore=store) as reader:
        conns = reader.connections
        img_c = _pick(conns, IMAGE_TYPES, image_topic, "image")
        pose_c = _pick(conns, POSE_TYPES, pose_topic, "pose")
        info_c = _pick(conns, CAMERA_INFO_TYPES, camera_info_topic, "camera info")
        if not img_c:
            raise ValueError(f"{p}: no sensor_msgs/Image or CompressedImage topic")
        if not pose_c:
            raise ValueError(f"{p}: no geometry_msgs/PoseStamped or nav_msgs/Odometry topic")
        camera = None
        if info_c:
            for conn, _, raw in reader.messages(connections=info_c):
                camera = camera_from_info(reader.deserialize(raw, conn.msgtype), **mount)
                break
        pose_t, poses = [], []
        for conn, t, raw in reader.messages(connections=pose_c):
            msg = reader.deserialize(raw, conn.msgtype)
            pose_t.append(_stamp_ns(msg, t))
            poses.append(pose_from_msg(msg, conn.msgtype))
        images, stamps = [], []
        for k, (conn, t, raw) in enumerate(reader.messages(connections=img_c)):
            if k % int(every):
                continue
            msg = reader.deserialize(raw, conn.msgtype)
            images.append(image_from_msg(msg, conn.msgtype))
            stamps.append(_stamp_ns(msg, t))
            if max_frames is not None and len(images) >= int(max_frames):
                break
    if not images:
        raise ValueError(f"{p}: no image messages on {img_c[0].topic}")
    shapes = {im.shape for im in images}
    if len(shapes) > 1:
        raise ValueError(f"{p}: images of different sizes {sorted(shapes)}")
    st = np.asarray(stamps, dtype=np.int64)
    pt = np.asarray(pose_t, dtype=np.int64)
    t0 = int(pt.min())  # seconds relative to the first pose keep float64 at ns precision
    aligned, ok = align_poses((st - t0) / 1e9, (pt - t0) / 1e9, np.asarray(poses), max_gap)
    if not ok.any():
        raise ValueError(f"{p}: no image is within {max_gap} s of a pose message")
    keep = np.flatnonzero(ok)
    return BagStream(
        images=np.stack([images[i] for i in keep]),
        poses=aligned[keep],
        stamps=st[keep],
        camera=camera,
        image_topic=img_c[0].topic,
        pose_topic=pose_c[0].topic,
        dropped=int((~ok).sum()),
    )


def iter_bag(path: str | Path, **kwargs: Any) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """``(image [h, w, 3] uint8, pose [3])`` pairs of a bag; see :func:`read_bag`."""
    yield from read_bag(path, **kwargs)
