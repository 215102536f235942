"""ROS bags without a ROS install: streaming frames, poses from topics or TF (§9.6).

Modules: :mod:`.reader` (:func:`open_bag`, :class:`BagSource`), :mod:`.camera_info`
(``CameraInfo`` intrinsics), :mod:`.encodings` (image messages to RGB), :mod:`.poses` (pose
messages, :class:`PoseTrack`), :mod:`.tf` (the TF tree), :mod:`.salvage` (damaged
recordings). Pure numpy / OpenCV / ``rosbags``; no ``jax``.
"""

from __future__ import annotations

from perception.bags.camera_info import camera_from_info
from perception.bags.encodings import IMAGE_TYPES, SUPPORTED_ENCODINGS, image_from_msg
from perception.bags.poses import (
    POSE_TYPES,
    PoseTrack,
    align_poses,
    pose_from_msg,
    yaw_from_quaternion,
)
from perception.bags.reader import (
    CAMERA_INFO_TYPES,
    BagSource,
    DamagedBagError,
    Frame,
    FrameCounts,
    camera_info_for,
    open_bag,
)
from perception.bags.salvage import SalvageReader
from perception.bags.tf import TF_TYPES, TFTree

__all__ = [
    "BagSource",
    "CAMERA_INFO_TYPES",
    "DamagedBagError",
    "Frame",
    "FrameCounts",
    "IMAGE_TYPES",
    "POSE_TYPES",
    "PoseTrack",
    "SUPPORTED_ENCODINGS",
    "SalvageReader",
    "TFTree",
    "TF_TYPES",
    "align_poses",
    "camera_from_info",
    "camera_info_for",
    "image_from_msg",
    "open_bag",
    "pose_from_msg",
    "yaw_from_quaternion",
]
