"""Camera intrinsics from a ``sensor_msgs/CameraInfo`` message (§9.6)."""

from __future__ import annotations

from typing import Any

import numpy as np

from perception.camera import PinholeCamera

__all__ = ["camera_from_info"]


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
