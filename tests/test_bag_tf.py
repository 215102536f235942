"""The TF tree against homogeneous 4x4 matrices (scipy rotations as the reference)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from perception.bags import TFTree


def _matrix(t, q):
    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(q).as_matrix()  # scipy: (x, y, z, w)
    m[:3, 3] = t
    return m


def test_chain_composition_matches_matrices():
    rng = np.random.default_rng(3)
    chain = ["map", "odom", "base_link", "camera"]
    recs, mats = [], []
    for parent, child in zip(chain[:-1], chain[1:], strict=True):
        t, q = rng.normal(size=3), Rotation.random(random_state=rng).as_quat()
        recs.append((0.0, "/" + parent, child, t, q, True))  # leading "/" as in ROS1
        mats.append(_matrix(t, q))
    tree = TFTree.from_transforms(recs)
    assert tree.chain("map", "camera") == chain
    pose, ok = tree.planar("map", "camera", [0.0, 5.0])
    m = mats[0] @ mats[1] @ mats[2]
    yaw = np.arctan2(m[1, 0], m[0, 0])  # heading of the composed rotation's x axis (z-y-x)
    assert ok.all()
    np.testing.assert_allclose(pose[0], [m[0, 3], m[1, 3], yaw], atol=1e-9)
    np.testing.assert_allclose(pose[1], pose[0])


def test_dynamic_edge_interpolates_and_refuses_gaps():
    recs = [
        (
            t,
            "odom",
            "base_link",
            (2.0 * t, 0.0, 0.0),
            (0.0, 0.0, np.sin(t / 4), np.cos(t / 4)),
            False,
        )
        for t in np.arange(31) / 10
    ]
    tree = TFTree.from_transforms(recs, max_gap=0.2)
    pose, ok = tree.planar("odom", "base_link", [0.5, 2.5, 3.1, 3.5, -0.3])
    assert ok.tolist() == [True, True, True, False, False]
    np.testing.assert_allclose(pose[:3, 0], [1.0, 5.0, 6.0])  # 3.1 s: held within the gap
    np.testing.assert_allclose(pose[:2, 2], [0.25, 1.25], atol=1e-9)  # yaw = t / 2
    # a slow edge (a localiser at 1 Hz) answers within twice its sample interval
    slow = TFTree.from_transforms(
        [(float(t), "map", "odom", (t, 0, 0), (0, 0, 0, 1), False) for t in range(4)]
    )
    assert slow.planar("map", "odom", [3.5, 5.5])[1].tolist() == [True, False]
    with pytest.raises(ValueError, match="no chain map -> ... -> base_link"):
        tree.chain("map", "base_link")
