"""Planar robot poses from ROS messages, and pose tracks interpolated in time (§9.6)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "POSE_TYPES",
    "PoseTrack",
    "align_poses",
    "norm_type",
    "pose_from_msg",
    "stamp_ns",
    "yaw_from_quaternion",
]

POSE_TYPES = (
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "nav_msgs/msg/Odometry",
)


def norm_type(msgtype: str) -> str:
    """``sensor_msgs/Image`` (ROS1) -> ``sensor_msgs/msg/Image`` (the rosbags name)."""
    parts = str(msgtype).split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return str(msgtype)


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Heading (rotation about ``z``) of a quaternion, in radians."""
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def pose_from_msg(msg: Any, msgtype: str) -> np.ndarray:
    """Planar pose ``[3]`` ``(x, y, yaw)`` of a ``PoseStamped``, ``PoseWithCovarianceStamped``
    or ``Odometry`` message."""
    t = norm_type(msgtype)
    if t == "geometry_msgs/msg/PoseStamped":
        pose = msg.pose
    elif t in ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseWithCovarianceStamped"):
        pose = msg.pose.pose
    else:
        raise ValueError(f"not a pose message type: {msgtype}")
    p, q = pose.position, pose.orientation
    return np.array([p.x, p.y, yaw_from_quaternion(q.x, q.y, q.z, q.w)], dtype=float)


def stamp_ns(msg: Any, fallback: int) -> int:
    """Header stamp of a message in nanoseconds, or ``fallback`` (the receive time)."""
    header = getattr(msg, "header", None)
    stamp = getattr(header, "stamp", None)
    if stamp is None:
        return int(fallback)
    sec = getattr(stamp, "sec", getattr(stamp, "secs", 0))
    nsec = getattr(stamp, "nanosec", getattr(stamp, "nsecs", 0))
    ns = int(sec) * 1_000_000_000 + int(nsec)
    return ns if ns > 0 else int(fallback)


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
    tp = np.asarray(pose_times, dtype=float).ravel()
    ps = np.asarray(poses, dtype=float)
    if ps.ndim != 2 or ps.shape[1] != 3 or ps.shape[0] != tp.shape[0]:
        raise ValueError(f"poses must be [P={tp.shape[0]}, 3], got {ps.shape}")
    if tp.size == 0:
        raise ValueError("no pose messages")
    return PoseTrack.from_samples(tp, ps, max_gap).at(image_times)


@dataclass(frozen=True, eq=False)
class PoseTrack:
    """Planar poses sampled in time, interpolated linearly (yaw along the shorter arc).

    Attributes:
        times: ``[P]`` sorted sample times (seconds, any origin).
        xy: ``[P, 2]`` positions.
        yaw: ``[P]`` unwrapped headings.
        max_gap: A query is answered only within ``max_gap`` seconds of a sample and of the
            sampled span.
    """

    times: np.ndarray
    xy: np.ndarray
    yaw: np.ndarray
    max_gap: float

    @classmethod
    def from_samples(cls, times, poses, max_gap: float = 0.2) -> PoseTrack:
        """A track from ``[P]`` times and ``[P, 3]`` poses ``(x, y, yaw)`` in any order."""
        tp = np.asarray(times, dtype=float).ravel()
        ps = np.asarray(poses, dtype=float).reshape(-1, 3)
        if tp.size == 0 or ps.shape[0] != tp.size:
            raise ValueError(f"need P >= 1 times and [P, 3] poses, got {tp.size}, {ps.shape}")
        if not max_gap >= 0:
            raise ValueError(f"max_gap must be >= 0, got {max_gap}")
        order = np.argsort(tp, kind="stable")
        return cls(tp[order], ps[order, :2], np.unwrap(ps[order, 2]), float(max_gap))

    @property
    def span(self) -> tuple[float, float]:
        """First and last sample time."""
        return (float(self.times[0]), float(self.times[-1]))

    def at(self, times) -> tuple[np.ndarray, np.ndarray]:
        """Poses ``[N, 3]`` at ``[N]`` times and ``[N]`` bool ok (NaN rows where not ok)."""
        ti = np.asarray(times, dtype=float).ravel()
        tp = self.times
        x = np.interp(ti, tp, self.xy[:, 0])
        y = np.interp(ti, tp, self.xy[:, 1])
        th = np.interp(ti, tp, self.yaw)
        th = (th + np.pi) % (2 * np.pi) - np.pi
        j = np.clip(np.searchsorted(tp, ti), 0, tp.size - 1)
        nearest = np.minimum(np.abs(tp[j] - ti), np.abs(tp[np.maximum(j - 1, 0)] - ti))
        g = self.max_gap
        ok = (nearest <= g) & (ti >= tp[0] - g) & (ti <= tp[-1] + g)
        out = np.stack([x, y, th], axis=1)
        out[~ok] = np.nan
        return out, ok
