"""Pinhole camera, robot poses and ground-plane terrain projection (§9.1, 9.6).

Frames and conventions:

* Map frame: metres, ``x`` east, ``y`` north, ``z`` up; the ground is the plane ``z = 0``.
* Robot pose ``(x, y, yaw)``: position in the map frame and heading ``yaw`` (radians,
  counter-clockwise from the map ``x`` axis).
* Robot frame: ``x`` forward, ``y`` left, ``z`` up, origin on the ground under the robot.
* Camera optical frame (OpenCV): ``z`` along the optical axis, ``x`` right, ``y`` down.
  Pixel ``(u, v)`` = (column, row); pixel centres sit at integer coordinates, so the ray of
  pixel ``(u, v)`` is ``K^-1 [u, v, 1]``.
* The camera is mounted at ``(mount_x, mount_y, mount_height)`` in the robot frame, turned
  by ``yaw`` (left positive) and tilted down by ``pitch`` (radians, down positive: ``pi/2``
  looks straight down with the top of the image pointing forward).
* Map grid: ``rows x cols`` cells of ``resolution`` metres, cell ``(row, col)`` covers
  ``x in [ox + col*res, ox + (col+1)*res)`` and ``y in [oy + row*res, oy + (row+1)*res)``;
  the flat cell index is ``row * cols + col``.

Everything is vectorised over pixels; the per-camera ground geometry (which robot-frame
ground point each pixel sees) is computed once in :class:`GroundRays` and reused per frame,
since the ground is flat and only the robot pose changes between frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

__all__ = [
    "GroundRays",
    "MapGrid",
    "PinholeCamera",
    "far_band",
    "ground_rays",
    "pixel_cells",
    "pixel_ground_points",
    "pose_matrix",
    "project_labels",
    "project_points",
    "project_stream",
    "robot_to_map",
]


@dataclass(frozen=True)
class PinholeCamera:
    """Pinhole camera intrinsics and its mounting on the robot.

    Attributes:
        width: Image width in pixels.
        height: Image height in pixels.
        fx: Focal length along ``u`` in pixels.
        fy: Focal length along ``v`` in pixels.
        cx: Principal point ``u`` coordinate (pixels).
        cy: Principal point ``v`` coordinate (pixels).
        mount_height: Height of the optical centre above the ground (metres, > 0).
        mount_x: Forward offset of the optical centre in the robot frame (metres).
        mount_y: Left offset of the optical centre in the robot frame (metres).
        pitch: Downward tilt of the optical axis (radians).
        yaw: Left turn of the optical axis relative to the robot heading (radians).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    mount_height: float = 1.2
    mount_x: float = 0.0
    mount_y: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0

    def __post_init__(self) -> None:
        if int(self.width) < 1 or int(self.height) < 1:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        vals = (self.fx, self.fy, self.cx, self.cy, self.mount_height, self.mount_x)
        vals += (self.mount_y, self.pitch, self.yaw)
        if not all(np.isfinite(v) for v in vals):
            raise ValueError("camera parameters must be finite")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if self.mount_height <= 0:
            raise ValueError(f"mount_height must be positive, got {self.mount_height}")

    @classmethod
    def from_fov(
        cls,
        width: int = 640,
        height: int = 480,
        hfov_deg: float = 75.0,
        **mount: float,
    ) -> PinholeCamera:
        """A camera with square pixels, centred principal point and horizontal field of view.

        Args:
            width: Image width in pixels.
            height: Image height in pixels.
            hfov_deg: Horizontal field of view in degrees, in ``(0, 180)``.
            **mount: ``mount_height``, ``mount_x``, ``mount_y``, ``pitch``, ``yaw``.

        Returns:
            The camera.
        """
        if not 0.0 < hfov_deg < 180.0:
            raise ValueError(f"hfov_deg must be in (0, 180), got {hfov_deg}")
        f = (width / 2.0) / np.tan(np.deg2rad(hfov_deg) / 2.0)
        return cls(width, height, f, f, (width - 1) / 2.0, (height - 1) / 2.0, **mount)

    @property
    def K(self) -> np.ndarray:  # noqa: N802 - conventional name
        """Intrinsic matrix ``[3, 3]``."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def rotation(self) -> np.ndarray:
        """Rotation ``[3, 3]`` from the camera optical frame to the robot frame."""
        # Columns: camera x (right), y (down), z (forward) in robot axes, level camera.
        r0 = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
        cp, sp = np.cos(self.pitch), np.sin(self.pitch)
        pitch = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])  # about robot y
        cy, sy = np.cos(self.yaw), np.sin(self.yaw)
        yaw = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])  # about robot z
        return yaw @ pitch @ r0

    @property
    def position(self) -> np.ndarray:
        """Optical centre ``[3]`` in the robot frame."""
        return np.array([self.mount_x, self.mount_y, self.mount_height], dtype=float)

    def rays(self) -> np.ndarray:
        """Ray direction of every pixel in the robot frame (not normalised).

        Returns:
            ``[height, width, 3]`` float array, ``R K^-1 [u, v, 1]``.
        """
        u = np.arange(self.width, dtype=float)
        v = np.arange(self.height, dtype=float)
        uu, vv = np.meshgrid(u, v)
        d_cam = np.stack(
            [(uu - self.cx) / self.fx, (vv - self.cy) / self.fy, np.ones_like(uu)], axis=-1
        )
        return d_cam @ self.rotation.T

    def horizon_row(self) -> float:
        """Image row of the horizon at the principal column (``-inf``/``inf`` if none)."""
        # Row v where the ray's robot-z component vanishes for u = cx.
        r = self.rotation
        # d_z = r[2,1]*(v-cy)/fy + r[2,2]; solve d_z = 0
        if abs(r[2, 1]) < 1e-12:
            return -np.inf if r[2, 2] < 0 else np.inf
        return float(self.cy - r[2, 2] * self.fy / r[2, 1])


@dataclass(frozen=True)
class MapGrid:
    """A metric map grid.

    Attributes:
        rows: Number of rows ``H`` (along map ``y``).
        cols: Number of columns ``W`` (along map ``x``).
        resolution: Cell side in metres (> 0).
        origin_x: Map ``x`` of the lower edge of column 0 (metres).
        origin_y: Map ``y`` of the lower edge of row 0 (metres).
    """

    rows: int
    cols: int
    resolution: float
    origin_x: float = 0.0
    origin_y: float = 0.0

    def __post_init__(self) -> None:
        if int(self.rows) < 1 or int(self.cols) < 1:
            raise ValueError(f"grid shape must be positive, got {self.rows}x{self.cols}")
        if not (np.isfinite(self.resolution) and self.resolution > 0):
            raise ValueError(f"resolution must be positive and finite, got {self.resolution}")
        if not (np.isfinite(self.origin_x) and np.isfinite(self.origin_y)):
            raise ValueError("origin must be finite")

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)``."""
        return (int(self.rows), int(self.cols))

    @property
    def n_cells(self) -> int:
        """``rows * cols``."""
        return int(self.rows) * int(self.cols)

    def world_to_cell(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cells holding map-frame points.

        Args:
            xy: ``[..., 2]`` map-frame points (metres); NaN points are outside.

        Returns:
            ``(row, col, inside)``: ``[...]`` int rows and columns (meaningful where
            ``inside``) and the ``[...]`` bool mask of points inside the grid.
        """
        xy = np.asarray(xy, dtype=float)
        if xy.shape[-1] != 2:
            raise ValueError(f"xy must have a last axis of size 2, got shape {xy.shape}")
        with np.errstate(invalid="ignore"):
            fc = np.floor((xy[..., 0] - self.origin_x) / self.resolution)
            fr = np.floor((xy[..., 1] - self.origin_y) / self.resolution)
            inside = (fc >= 0) & (fc < self.cols) & (fr >= 0) & (fr < self.rows)
        row = np.where(inside, fr, -1).astype(np.int64)
        col = np.where(inside, fc, -1).astype(np.int64)
        return row, col, inside

    def cell_centers(self) -> np.ndarray:
        """Map-frame centre of every cell, ``[rows, cols, 2]`` (x, y)."""
        x = self.origin_x + (np.arange(self.cols) + 0.5) * self.resolution
        y = self.origin_y + (np.arange(self.rows) + 0.5) * self.resolution
        xx, yy = np.meshgrid(x, y)
        return np.stack([xx, yy], axis=-1)


class GroundRays(NamedTuple):
    """Per-pixel ground geometry of one camera, in the robot frame.

    Attributes:
        points: ``[h, w, 2]`` robot-frame ``(x, y)`` ground point each pixel sees (NaN where
            the pixel does not hit the ground).
        valid: ``[h, w]`` bool, the pixel's ray goes below the horizon (and within
            ``max_range`` when one was given).
        camera: The camera these were computed for.
    """

    points: np.ndarray
    valid: np.ndarray
    camera: PinholeCamera


def ground_rays(camera: PinholeCamera, max_range: float | None = None) -> GroundRays:
    """Intersect every pixel's ray with the ground plane ``z = 0`` (robot frame).

    The ray of pixel ``(u, v)`` is ``c + t R K^-1 [u, v, 1]``, ``t > 0`` (§9.6); it hits
    the ground at ``t = -c_z / d_z`` when ``d_z < 0``. Pixels on or above the horizon
    (``d_z >= 0``) do not project.

    Args:
        camera: The camera.
        max_range: Optional horizontal distance (metres) from the optical centre beyond
            which ground hits are dropped.

    Returns:
        The :class:`GroundRays`.
    """
    if max_range is not None and not (np.isfinite(max_range) and max_range > 0):
        raise ValueError(f"max_range must be positive and finite, got {max_range}")
    d = camera.rays()
    c = camera.position
    dz = d[..., 2]
    valid = dz < -1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(valid, -c[2] / np.where(valid, dz, -1.0), np.nan)
    pts = c[:2] + t[..., None] * d[..., :2]
    if max_range is not None:
        dist = np.hypot(pts[..., 0] - c[0], pts[..., 1] - c[1])
        valid &= dist <= max_range
    pts = np.where(valid[..., None], pts, np.nan)
    return GroundRays(pts, valid, camera)


def far_band(
    camera: PinholeCamera, max_range: float, n_segments: int, span: float = 1.0
) -> tuple[int, int] | None:
    """Rows of the far ground, where one superpixel of the frame spans more than ``span``.

    A superpixel of ``n_segments`` per frame is about ``S = sqrt(w h / n_segments)`` rows
    high. Along the centre column, row ``r`` sees the ground at range ``d(r)``; the band
    runs from half a superpixel above the first row within ``max_range`` (so superpixels
    there do not straddle the horizon's tree line or sky) down to the first row ``r``
    where ``d(r) - d(r + S) <= span``: below it a superpixel covers at most ``span``
    metres of range. Such rows are cut finer (``USSLConfig.fine_rows``).

    Args:
        camera: The camera.
        max_range: Range (metres) of the projection; farther ground does not count.
        n_segments: SLIC superpixels per frame.
        span: Range (metres) one superpixel may cover, e.g. the map's cell.

    Returns:
        ``(r0, r1)`` with ``r0 + 1 < r1``, or None when no row sees ground within range.
    """
    if not (np.isfinite(max_range) and max_range > 0 and np.isfinite(span) and span > 0):
        raise ValueError(f"max_range and span must be positive, got {max_range}, {span}")
    if int(n_segments) < 1:
        raise ValueError(f"n_segments must be >= 1, got {n_segments}")
    rays = ground_rays(camera)
    u = min(max(int(round(camera.cx)), 0), camera.width - 1)
    c = camera.position
    d = np.hypot(rays.points[:, u, 0] - c[0], rays.points[:, u, 1] - c[1])
    d = np.where(rays.valid[:, u], d, 1e12)
    near = np.flatnonzero(d <= max_range)
    if near.size == 0:
        return None
    s = max(int(round(np.sqrt(camera.width * camera.height / int(n_segments)))), 1)
    top = int(near[0])
    below = np.concatenate([d[s:], np.zeros(s)])  # past the last row: range 0
    wide = (d - below > span) & (np.arange(camera.height) >= top)
    r1 = top + int(np.argmin(wide[top:])) if not wide[top:].all() else camera.height
    r0 = max(top - (s + 1) // 2, 0)
    return (r0, r1) if r1 > r0 + 1 else None


def _check_pose(pose: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    p = np.asarray(pose, dtype=float)
    if p.shape != (3,):
        raise ValueError(f"pose must be (x, y, yaw), got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"pose must be finite, got {p}")
    return p


def pose_matrix(pose: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    """Homogeneous robot-to-map transform ``[3, 3]`` of a planar pose ``(x, y, yaw)``."""
    x, y, yaw = _check_pose(pose)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])


def robot_to_map(points: np.ndarray, pose: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    """Transform robot-frame ground points ``[..., 2]`` into the map frame ``[..., 2]``."""
    x, y, yaw = _check_pose(pose)
    points = np.asarray(points, dtype=float)
    if points.shape[-1] != 2:
        raise ValueError(f"points must have a last axis of size 2, got shape {points.shape}")
    c, s = np.cos(yaw), np.sin(yaw)
    px, py = points[..., 0], points[..., 1]
    return np.stack([c * px - s * py + x, s * px + c * py + y], axis=-1)


def _rays_of(camera: PinholeCamera | GroundRays, max_range: float | None) -> GroundRays:
    if isinstance(camera, GroundRays):
        if max_range is not None:
            raise ValueError("max_range is fixed when GroundRays are precomputed")
        return camera
    if isinstance(camera, PinholeCamera):
        return ground_rays(camera, max_range)
    raise TypeError(f"expected PinholeCamera or GroundRays, got {type(camera).__name__}")


def pixel_ground_points(
    camera: PinholeCamera | GroundRays,
    pose: np.ndarray | tuple[float, float, float],
    max_range: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Map-frame ground point seen by every pixel.

    Args:
        camera: The camera, or its precomputed :class:`GroundRays`.
        pose: Robot pose ``(x, y, yaw)``.
        max_range: Optional range limit (only with a camera).

    Returns:
        ``(points [h, w, 2], valid [h, w])``; points are NaN where not valid.
    """
    rays = _rays_of(camera, max_range)
    return robot_to_map(rays.points, pose), rays.valid


def pixel_cells(
    camera: PinholeCamera | GroundRays,
    pose: np.ndarray | tuple[float, float, float],
    grid: MapGrid,
    max_range: float | None = None,
) -> np.ndarray:
    """Which map cell each pixel sees (the inverse of the terrain projection).

    Args:
        camera: The camera, or its precomputed :class:`GroundRays`.
        pose: Robot pose ``(x, y, yaw)``.
        grid: The map grid.
        max_range: Optional range limit (only with a camera).

    Returns:
        ``[h, w]`` int64 flat cell index ``row * cols + col``; -1 for pixels above the
        horizon, beyond range, or hitting the ground outside the map.
    """
    pts, valid = pixel_ground_points(camera, pose, max_range)
    row, col, inside = grid.world_to_cell(pts)
    inside &= valid
    return np.where(inside, row * grid.cols + col, -1)


def _check_labels(label_image: np.ndarray, shape: tuple[int, int], n_labels: int) -> np.ndarray:
    lab = np.asarray(label_image)
    if lab.shape != shape:
        raise ValueError(f"label image shape {lab.shape} does not match camera {shape}")
    if not np.issubdtype(lab.dtype, np.integer):
        raise ValueError(f"label image must be integer, got dtype {lab.dtype}")
    if lab.size and lab.max() >= n_labels:
        raise ValueError(f"label {lab.max()} out of range for n_labels={n_labels}")
    return lab.astype(np.int64, copy=False)


def project_labels(
    label_image: np.ndarray,
    camera: PinholeCamera | GroundRays,
    pose: np.ndarray | tuple[float, float, float],
    grid: MapGrid,
    n_labels: int,
    counts: np.ndarray | None = None,
    max_range: float | None = None,
) -> np.ndarray:
    """Project one label image onto the ground: per-label hit counts on the map (§9.1).

    Every pixel below the horizon whose ground point falls inside the map adds one hit to
    its label's grid at that cell. A cell can hold several labels; successive frames
    accumulate through ``counts``. Negative labels (unlabelled pixels) are ignored.

    Args:
        label_image: ``[h, w]`` int labels in ``[0, n_labels)`` (or negative to ignore).
        camera: The camera, or its precomputed :class:`GroundRays`.
        pose: Robot pose ``(x, y, yaw)`` of this frame.
        grid: The map grid.
        n_labels: Number of labels ``M``.
        counts: Optional ``[M, rows, cols]`` counts to add to (not modified).
        max_range: Optional range limit (only with a camera).

    Returns:
        ``[M, rows, cols]`` int64 hit counts (``counts`` plus this frame).
    """
    rays = _rays_of(camera, max_range)
    if int(n_labels) < 1:
        raise ValueError(f"n_labels must be positive, got {n_labels}")
    lab = _check_labels(label_image, rays.valid.shape, int(n_labels))
    cells = pixel_cells(rays, pose, grid)
    keep = (cells >= 0) & (lab >= 0)
    idx = lab[keep] * grid.n_cells + cells[keep]
    hits = np.bincount(idx, minlength=int(n_labels) * grid.n_cells)
    hits = hits.reshape(int(n_labels), grid.rows, grid.cols)
    if counts is not None:
        counts = np.asarray(counts)
        if counts.shape != hits.shape:
            raise ValueError(f"counts shape {counts.shape} != {hits.shape}")
        hits = hits + counts
    return hits.astype(np.int64, copy=False)


def project_stream(
    label_images: np.ndarray,
    poses: np.ndarray,
    camera: PinholeCamera | GroundRays,
    grid: MapGrid,
    n_labels: int,
    max_range: float | None = None,
) -> np.ndarray:
    """Project a stream of label images and accumulate the hit counts (§9.1).

    Args:
        label_images: ``[N, h, w]`` int labels.
        poses: ``[N, 3]`` robot poses, one per image.
        camera: The camera, or its precomputed :class:`GroundRays`.
        grid: The map grid.
        n_labels: Number of labels ``M``.
        max_range: Optional range limit (only with a camera).

    Returns:
        ``[M, rows, cols]`` int64 hit counts summed over the stream.
    """
    rays = _rays_of(camera, max_range)
    poses = np.asarray(poses, dtype=float)
    if poses.ndim != 2 or poses.shape[1] != 3:
        raise ValueError(f"poses must be [N, 3], got shape {poses.shape}")
    if len(label_images) != len(poses):
        raise ValueError(f"{len(label_images)} images but {len(poses)} poses")
    total = np.zeros((int(n_labels), grid.rows, grid.cols), dtype=np.int64)
    for image, pose in zip(label_images, poses, strict=True):
        total += project_labels(image, rays, pose, grid, n_labels)
    return total


def project_points(
    camera: PinholeCamera,
    pose: np.ndarray | tuple[float, float, float],
    points: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Project map-frame 3D points into the image (forward pinhole model).

    Args:
        camera: The camera.
        pose: Robot pose ``(x, y, yaw)``.
        points: ``[N, 3]`` map-frame points (metres).

    Returns:
        ``(uv [N, 2], in_front [N])``: pixel coordinates (``u`` column, ``v`` row) and
        whether the point is in front of the camera.
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must be [N, 3], got shape {pts.shape}")
    x, y, yaw = _check_pose(pose)
    c, s = np.cos(yaw), np.sin(yaw)
    dx, dy = pts[:, 0] - x, pts[:, 1] - y
    robot = np.stack([c * dx + s * dy, -s * dx + c * dy, pts[:, 2]], axis=-1)
    cam = (robot - camera.position) @ camera.rotation  # R^T (p - c)
    z = cam[:, 2]
    in_front = z > 1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        u = camera.fx * cam[:, 0] / z + camera.cx
        v = camera.fy * cam[:, 1] / z + camera.cy
    return np.stack([u, v], axis=-1), in_front
