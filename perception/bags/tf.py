"""The TF tree of a bag (``/tf`` and ``/tf_static``): chains of transforms in time (§9.6).

Each ``geometry_msgs/TransformStamped`` gives the pose of ``child_frame_id`` in
``header.frame_id``: ``p_parent = R(q) p_child + t``. A frame has one parent, so the frames
form a tree; the pose of ``robot`` in ``world`` is the composition along the chain
``world -> f_1 -> ... -> robot``::

    T_world_robot(t) = T_world_f1(t) o T_f1_f2(t) o ... o T_fn_robot(t),
    (R_a, t_a) o (R_b, t_b) = (R_a R_b, R_a t_b + t_a).

Static transforms (``/tf_static``) hold at every time; a dynamic edge is interpolated
between its two nearest samples (translation linearly, rotation by normalised linear
interpolation of the quaternions, the shorter way round), and answers only within its
sampled span and within ``gap`` seconds of a sample, where ``gap`` is the larger of
``max_gap`` and twice the edge's median sample interval (``map -> odom`` from a localiser
comes far less often than ``odom -> base_link``). The planar pose is ``(x, y, yaw)`` of the
composed transform.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

__all__ = ["TF_TYPES", "TFTree", "quat_multiply", "quat_rotate"]

TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a b`` of ``[..., 4]`` quaternions ``(x, y, z, w)``."""
    ax, ay, az, aw = np.moveaxis(np.asarray(a, dtype=float), -1, 0)
    bx, by, bz, bw = np.moveaxis(np.asarray(b, dtype=float), -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate ``[..., 3]`` vectors by unit ``[..., 4]`` quaternions ``(x, y, z, w)``."""
    q = np.asarray(q, dtype=float)
    u, w = q[..., :3], q[..., 3:]
    v = np.asarray(v, dtype=float)
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def _unit(q: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    return q / np.where(n > 0, n, 1.0)


@dataclass(frozen=True, eq=False)
class _Edge:
    parent: str
    times: np.ndarray  # [P] sorted (a single sample for a static edge)
    trans: np.ndarray  # [P, 3]
    quat: np.ndarray  # [P, 4]
    static: bool
    gap: float

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = t.shape[0]
        if self.static:
            return (
                np.broadcast_to(self.trans[-1], (n, 3)),
                np.broadcast_to(self.quat[-1], (n, 4)),
                np.ones(n, dtype=bool),
            )
        tp = self.times
        hi = np.clip(np.searchsorted(tp, t), 1, max(tp.size - 1, 1))
        lo = hi - 1 if tp.size > 1 else np.zeros_like(hi)
        hi = np.minimum(hi, tp.size - 1)
        span = tp[hi] - tp[lo]
        a = np.clip(np.where(span > 0, (t - tp[lo]) / np.where(span > 0, span, 1.0), 0.0), 0, 1)
        trans = self.trans[lo] + a[:, None] * (self.trans[hi] - self.trans[lo])
        q0, q1 = self.quat[lo], self.quat[hi]
        q1 = np.where(((q0 * q1).sum(-1) < 0)[:, None], -q1, q1)
        quat = _unit(q0 + a[:, None] * (q1 - q0))
        nearest = np.minimum(np.abs(tp[lo] - t), np.abs(tp[hi] - t))
        ok = (nearest <= self.gap) & (t >= tp[0] - self.gap) & (t <= tp[-1] + self.gap)
        return trans, quat, ok


def _frame(name: str) -> str:
    return str(name).lstrip("/")


@dataclass(frozen=True, eq=False)
class TFTree:
    """The transforms of a bag by child frame.

    Attributes:
        edges: Child frame -> its edge (parent, samples).
    """

    edges: dict[str, _Edge]

    @classmethod
    def from_transforms(
        cls,
        transforms: Iterable[tuple[float, str, str, np.ndarray, np.ndarray, bool]],
        max_gap: float = 0.2,
    ) -> TFTree:
        """Build the tree from ``(time_s, parent, child, translation [3], quaternion [4]
        (x, y, z, w), static)`` records; a child keeps its first parent."""
        raw: dict[str, tuple[str, bool, list]] = {}
        for t, parent, child, trans, quat, static in transforms:
            p, c = _frame(parent), _frame(child)
            if c not in raw:
                raw[c] = (p, bool(static), [])
            if raw[c][0] != p:
                continue
            raw[c][2].append((float(t), np.asarray(trans, float), np.asarray(quat, float)))
        edges = {}
        for child, (parent, static, samples) in raw.items():
            samples.sort(key=lambda s: s[0])
            times = np.array([s[0] for s in samples])
            gap = float(max_gap)
            if times.size > 2:
                gap = max(gap, 2.0 * float(np.median(np.diff(times))))
            edges[child] = _Edge(
                parent,
                times,
                np.stack([s[1] for s in samples]),
                _unit(np.stack([s[2] for s in samples])),
                static,
                gap,
            )
        return cls(edges)

    @property
    def frames(self) -> set[str]:
        """Every frame named in the tree."""
        return set(self.edges) | {e.parent for e in self.edges.values()}

    def chain(self, world: str, robot: str) -> list[str]:
        """Frames from ``world`` down to ``robot``.

        Raises:
            ValueError: When ``robot`` is not below ``world``, naming the frames there are.
        """
        world, robot = _frame(world), _frame(robot)
        path, f = [robot], robot
        while f != world:
            if f not in self.edges or len(path) > len(self.edges) + 1:
                have = ", ".join(
                    f"{e.parent} -> {c}" for c, e in sorted(self.edges.items(), key=str)
                )
                raise ValueError(
                    f"the TF tree has no chain {world} -> ... -> {robot} (transforms: {have})"
                )
            f = self.edges[f].parent
            path.append(f)
        return path[::-1]

    def planar(self, world: str, robot: str, times) -> tuple[np.ndarray, np.ndarray]:
        """Planar pose ``(x, y, yaw)`` of ``robot`` in ``world`` at ``[N]`` times.

        Returns:
            ``(poses [N, 3], ok [N] bool)``: NaN rows where a dynamic edge of the chain has
            no sample near the time.
        """
        t = np.asarray(times, dtype=float).ravel()
        n = t.shape[0]
        trans = np.zeros((n, 3))
        quat = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
        ok = np.ones(n, dtype=bool)
        for child in self.chain(world, robot)[1:]:
            tr, q, good = self.edges[child].at(t)
            trans = quat_rotate(quat, tr) + trans
            quat = _unit(quat_multiply(quat, q))
            ok &= good
        x, y, z, w = quat.T
        yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        out = np.stack([trans[:, 0], trans[:, 1], yaw], axis=1)
        out[~ok] = np.nan
        return out, ok
