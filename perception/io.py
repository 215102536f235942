"""Robot logs: camera images and poses from ROS bags, camera intrinsics (§9.6).

The bag reading lives in :mod:`perception.bags` (streaming frames, poses from pose topics
or the TF tree, several cameras, damaged recordings); this module keeps the camera YAML
and ``CameraInfo`` helpers and the in-memory :func:`read_bag` for short bags:

* images: ``sensor_msgs/Image`` (see :mod:`perception.bags.encodings` for the encodings)
  and ``sensor_msgs/CompressedImage`` (any format OpenCV decodes);
* poses: ``geometry_msgs/PoseStamped``, ``PoseWithCovarianceStamped``, ``nav_msgs/Odometry``
  or the TF tree, reduced to the planar pose ``(x, y, yaw)`` of :mod:`perception.camera`;
* intrinsics: ``sensor_msgs/CameraInfo`` (its ``k`` matrix), or a YAML file in the ROS
  ``camera_calibration`` format (``image_width``, ``image_height``, ``camera_matrix``) or
  with plain ``width``, ``height``, ``fx``, ``fy``, ``cx``, ``cy`` keys.

Each image is paired with the robot pose at its time stamp (the header stamp, or the bag's
receive time when the header has none), linearly interpolated between the two nearest pose
samples (yaw along the shorter arc). Images farther than ``max_gap`` seconds from any pose,
or outside the span of the poses, are dropped and counted.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from perception.bags.camera_info import camera_from_info
from perception.bags.encodings import IMAGE_TYPES, image_from_msg
from perception.bags.poses import POSE_TYPES, align_poses, pose_from_msg, yaw_from_quaternion
from perception.bags.reader import CAMERA_INFO_TYPES, FrameCounts, open_bag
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


def _read_mapping(path: str | Path, expected: str) -> dict:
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


def load_camera_yaml(
    path: str | Path, intrinsics: PinholeCamera | None = None, **mount: float
) -> PinholeCamera:
    """Camera intrinsics (and optionally its mounting) from a YAML file.

    Accepted keys: the ROS ``camera_calibration`` format (``image_width``, ``image_height``,
    ``camera_matrix: {rows: 3, cols: 3, data: [...]}``), or ``width``, ``height``, ``fx``,
    ``fy``, ``cx``, ``cy``. Optional mounting keys ``mount_height``, ``mount_x``, ``mount_y``,
    ``pitch``, ``yaw`` (radians; or ``pitch_deg`` / ``yaw_deg``); keyword arguments
    override them. A file with only mounting keys takes the intrinsics from
    ``intrinsics`` (e.g. the bag's ``CameraInfo``). A misspelt key close to a known one
    (``mount_heigth``), a key given both in radians and in degrees, a non-number, and a
    ``pitch`` beyond 90 degrees or a ``yaw`` beyond a full turn in radians (degrees written
    as radians) are refused.

    Raises:
        FileNotFoundError: When the file does not exist.
        ValueError: Naming the missing or malformed field.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"camera YAML not found: {p}")
    meta = _read_mapping(p, "a mapping")
    has_k = any(k in meta for k in ("camera_matrix", "width", "fx"))
    if not has_k and intrinsics is not None:
        c = intrinsics
        meta = {"width": c.width, "height": c.height, "fx": c.fx, "fy": c.fy}
        meta |= {"cx": c.cx, "cy": c.cy} | _read_mapping(p, "a mapping")
    elif not has_k:
        raise ValueError(
            f"{p}: no intrinsics (camera_matrix or width/height/fx/fy/cx/cy) and the bag has "
            "no CameraInfo to take them from"
        )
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
    m = _mounting(meta, p)
    m.update(mount)
    return PinholeCamera(w, h, fx, fy, cx, cy, **m)


CAMERA_FIELDS = (
    "image_width",
    "image_height",
    "camera_name",
    "camera_matrix",
    "distortion_model",
    "distortion_coefficients",
    "rectification_matrix",
    "projection_matrix",
    "width",
    "height",
    "fx",
    "fy",
    "cx",
    "cy",
    "mount_height",
    "mount_x",
    "mount_y",
    "pitch",
    "yaw",
    "pitch_deg",
    "yaw_deg",
)
"""The keys a camera YAML may hold (ROS ``camera_calibration`` and the plain ones)."""


def _number(meta: dict, key: str, p: Path) -> float:
    v = meta[key]
    try:
        if isinstance(v, bool):
            raise TypeError
        return float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{p}: field '{key}' must be a number, got {v!r}") from None


def _mounting(meta: dict, p: Path) -> dict[str, float]:
    """The mounting keys of a camera YAML, checked: a key close to a known one the file lacks
    (``mount_heigth``) is a typo that would leave the default mounting in place; ``pitch`` and
    ``pitch_deg`` (or ``yaw`` and ``yaw_deg``) together are ambiguous; a pitch in radians
    beyond 90 degrees or a yaw beyond a full turn is almost surely degrees."""
    import difflib

    absent = [k for k in CAMERA_FIELDS if k not in meta]
    for key in meta:
        close = difflib.get_close_matches(str(key), absent, n=1, cutoff=0.75)
        if key not in CAMERA_FIELDS and close:
            raise ValueError(f"{p}: unknown field '{key}': did you mean '{close[0]}'?")
    m: dict[str, float] = {}
    for key in ("mount_height", "mount_x", "mount_y", "pitch", "yaw"):
        if key in meta and f"{key}_deg" in meta:
            raise ValueError(f"{p}: give '{key}' (radians) or '{key}_deg', not both")
        if key in meta:
            m[key] = _number(meta, key, p)
        elif f"{key}_deg" in meta:
            m[key] = float(np.deg2rad(_number(meta, f"{key}_deg", p)))
    limits = {"pitch": np.pi / 2, "yaw": 2 * np.pi}
    for key, lim in limits.items():
        if key in meta and abs(m[key]) > lim:
            raise ValueError(
                f"{p}: '{key}: {meta[key]}' is in radians ({np.rad2deg(m[key]):.0f} degrees); "
                f"for degrees write '{key}_deg: {meta[key]}'"
            )
    return m


@dataclass(frozen=True, eq=False)
class BagStream:
    """Images and aligned poses read from a bag (all in memory: short bags only).

    Attributes:
        images: ``[N, h, w, 3]`` uint8 RGB frames that got a pose.
        poses: ``[N, 3]`` robot poses ``(x, y, yaw)`` at the frames' times.
        stamps: ``[N]`` int64 frame times (nanoseconds).
        camera: Intrinsics from the ``CameraInfo`` topic (mount from the reader's
            arguments), or None when the bag has none.
        image_topic: The image topic read.
        pose_topic: The pose source read (a topic, or ``TF a -> b -> c``).
        dropped: Frames dropped for want of a pose within ``max_gap``.
        times: ``[N]`` seconds from the bag's start time.
    """

    images: np.ndarray
    poses: np.ndarray
    stamps: np.ndarray
    camera: PinholeCamera | None
    image_topic: str
    pose_topic: str
    dropped: int
    times: np.ndarray

    def __len__(self) -> int:
        return int(self.images.shape[0])

    def __iter__(self) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """``(image, pose)`` pairs."""
        return iter(zip(self.images, self.poses, strict=True))


def read_bag(
    path: str | Path,
    image_topic: str | None = None,
    pose_topic: str | None = None,
    camera_info_topic: str | None = None,
    max_gap: float = 0.2,
    every: int = 1,
    max_frames: int | None = None,
    tf: str | None = None,
    **mount: float,
) -> BagStream:
    """Read a bag into time-aligned ``(image, pose)`` pairs, all in memory (§9.6).

    For long bags stream with :func:`perception.bags.open_bag` instead.

    Args:
        path: A ROS1 ``.bag``, a ROS2 bag folder, a bare ``.mcap`` or ``.db3``.
        image_topic: Image topic (default: the only one).
        pose_topic: Pose topic (default: the only one; with none, the TF tree).
        camera_info_topic: ``CameraInfo`` topic (default: the image topic's namespace).
        max_gap: Largest time (seconds) between a frame and the nearest pose.
        every: Keep every ``every``-th image message.
        max_frames: Stop after this many kept frames.
        tf: ``"WORLD:ROBOT"`` TF frames for the poses.
        **mount: Camera mounting for the ``CameraInfo`` camera (see
            :func:`perception.bags.camera_info.camera_from_info`).

    Returns:
        The :class:`BagStream`.

    Raises:
        FileNotFoundError: When the bag does not exist.
        ValueError: On missing or ambiguous topics, or when no frame gets a pose.
    """
    if int(every) < 1:
        raise ValueError(f"every must be >= 1, got {every}")
    src = open_bag(path, image_topic, pose_topic, camera_info_topic, tf, max_gap, **mount)
    counts = FrameCounts()
    frames = list(src.frames(every=every, max_frames=max_frames, counts=counts))
    if not frames:
        raise ValueError(f"{path}: no image is within {max_gap} s of a pose message")
    return BagStream(
        images=np.stack([f.image for f in frames]),
        poses=np.stack([f.pose for f in frames]),
        stamps=np.array([f.stamp for f in frames], dtype=np.int64),
        camera=src.camera,
        image_topic=src.image_topic,
        pose_topic=src.pose_source,
        dropped=counts.no_pose,
        times=np.array([f.time for f in frames]),
    )


def iter_bag(path: str | Path, **kwargs: Any) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """``(image [h, w, 3] uint8, pose [3])`` pairs of a bag, streamed (see :func:`read_bag`
    for the arguments)."""
    every = int(kwargs.pop("every", 1))
    max_frames = kwargs.pop("max_frames", None)
    src = open_bag(path, **kwargs)
    for f in src.frames(every=every, max_frames=max_frames):
        yield f.image, f.pose
