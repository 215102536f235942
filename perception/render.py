"""Synthetic scene renderer standing in for a 3D engine (§9.6).

A terrain map (grass, gravel, road on a :class:`~perception.camera.MapGrid`) plus
axis-aligned box buildings, seen by a :class:`~perception.camera.PinholeCamera` on a robot
driving a trajectory. Ground texture comes from scikit-image's bundled grass and gravel
photographs (``skimage.data.grass()``, ``skimage.data.gravel()``), building walls from
``skimage.data.brick()``; textures are tinted per terrain and tiled in world coordinates,
so the same patch of ground looks the same in every frame. Above the horizon is sky;
ground outside the map is class ``unlabeled``.

Each frame gives an RGB image ``[h, w, 3]`` uint8 and a ground-truth class image
``[h, w]`` with the classes of :mod:`perception.classes`. Ground pixels use exactly the
ray/ground intersection of :func:`perception.camera.pixel_ground_points`, so a terrain
pixel projects onto a cell of its own class.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from perception.camera import (
    GroundRays,
    MapGrid,
    PinholeCamera,
    ground_rays,
    project_points,
    robot_to_map,
)
from perception.classes import BUILDING, GRASS, GRAVEL, ROAD, SKY, TERRAIN_CLASSES, UNLABELED

__all__ = [
    "DEFAULT_LOOK",
    "Building",
    "Look",
    "RenderedFrame",
    "Scene",
    "TerrainDrive",
    "drive_poses",
    "render_drive",
    "render_frame",
    "terrain_demonstrations",
]


@dataclass(frozen=True)
class Building:
    """An axis-aligned box on the ground, ``[x0, x1] x [y0, y1] x [0, height]`` (metres)."""

    x0: float
    y0: float
    x1: float
    y1: float
    height: float

    def __post_init__(self) -> None:
        vals = (self.x0, self.y0, self.x1, self.y1, self.height)
        if not all(np.isfinite(v) for v in vals):
            raise ValueError("building coordinates must be finite")
        if not (self.x1 > self.x0 and self.y1 > self.y0 and self.height > 0):
            raise ValueError(f"degenerate building {self}")


@dataclass(frozen=True, eq=False)
class Scene:
    """A terrain map and buildings.

    Attributes:
        terrain: ``[rows, cols]`` int ground class per cell (grass, gravel, road or
            unlabeled).
        grid: The map grid of ``terrain``.
        buildings: Box buildings (inside or outside the map).
        texture_scale: Metres covered by one 512-pixel texture tile, per ground class.
    """

    terrain: np.ndarray
    grid: MapGrid
    buildings: tuple[Building, ...] = ()
    texture_scale: dict[int, float] = field(
        default_factory=lambda: {GRASS: 3.0, GRAVEL: 2.0, ROAD: 1.5, UNLABELED: 4.0}
    )

    def __post_init__(self) -> None:
        t = np.asarray(self.terrain)
        if t.shape != self.grid.shape:
            raise ValueError(f"terrain shape {t.shape} != grid shape {self.grid.shape}")
        if not np.issubdtype(t.dtype, np.integer):
            raise ValueError("terrain must be integer classes")
        allowed = (*TERRAIN_CLASSES, UNLABELED)
        if not np.all(np.isin(t, allowed)):
            raise ValueError(f"terrain cells must be one of classes {allowed}")

    def footprint(self) -> np.ndarray:
        """``[rows, cols]`` bool, cells whose centre lies under a building."""
        c = self.grid.cell_centers()
        fp = np.zeros(self.grid.shape, dtype=bool)
        for b in self.buildings:
            fp |= (
                (c[..., 0] >= b.x0)
                & (c[..., 0] <= b.x1)
                & (c[..., 1] >= b.y0)
                & (c[..., 1] <= b.y1)
            )
        return fp


class RenderedFrame(NamedTuple):
    """One rendered frame.

    Attributes:
        rgb: ``[h, w, 3]`` uint8 image.
        classes: ``[h, w]`` int64 ground-truth classes.
        pose: ``[3]`` robot pose ``(x, y, yaw)``.
        cells: ``[h, w]`` flat map cell each pixel's ground point lies in (-1 for sky,
            buildings and ground outside the map).
    """

    rgb: np.ndarray
    classes: np.ndarray
    pose: np.ndarray
    cells: np.ndarray


@lru_cache(maxsize=1)
def _textures() -> dict[str, np.ndarray]:
    from scipy.ndimage import gaussian_filter
    from skimage import data

    out = {}
    for name in ("grass", "gravel", "brick"):
        out[name] = getattr(data, name)().astype(np.float32) / 255.0
    # Procedural textures for the second drive (not photographs of the first one):
    rng = np.random.default_rng(20)
    noise = rng.standard_normal((3, 512, 512)).astype(np.float32)
    # long thin blades, leaning one way
    out["blades"] = gaussian_filter(noise[0], (6.0, 0.7), mode="wrap")
    # pebbles: blobs of a few pixels with dark gaps
    blobs = gaussian_filter(noise[1], 3.0, mode="wrap")
    out["pebbles"] = np.tanh(4.0 * blobs / blobs.std()) + 0.3 * noise[1]
    # asphalt: fine grain with sparse bright chips
    out["asphalt"] = gaussian_filter(noise[2], 0.6, mode="wrap") + 2.5 * (noise[2] > 2.6)
    for name, t in out.items():
        t = (t - t.mean()) / (t.std() + 1e-6)  # zero mean, unit contrast
        out[name] = np.clip(t, -3.0, 3.0)
    return out


@dataclass(frozen=True)
class Look:
    """How the renderer paints a scene: textures, tints, sky, light and sensor.

    Attributes:
        ground: Per ground class ``(texture, tint RGB in [0, 1], contrast)``; textures are
            ``grass``, ``gravel``, ``brick`` (scikit-image photographs) or the procedural
            ``blades``, ``pebbles``, ``asphalt``.
        brick_tint: Tint of the building walls.
        sky: ``(horizon RGB, zenith RGB)``.
        haze: Haze colour.
        light: Per-channel gain of the light (colour cast and exposure).
        vignette: Darkening toward the image corners (0: none).
        noise: Standard deviation of the sensor noise (fraction of full scale).
    """

    ground: dict = field(
        default_factory=lambda: {
            GRASS: ("grass", (0.30, 0.55, 0.18), 0.30),
            GRAVEL: ("gravel", (0.62, 0.58, 0.50), 0.30),
            ROAD: ("gravel", (0.30, 0.30, 0.32), 0.15),
            UNLABELED: ("grass", (0.42, 0.33, 0.22), 0.25),
        }
    )
    brick_tint: tuple[float, float, float] = (0.62, 0.30, 0.22)
    sky: tuple = ((0.80, 0.86, 0.95), (0.35, 0.55, 0.90))
    haze: tuple[float, float, float] = (0.75, 0.80, 0.86)
    light: tuple[float, float, float] = (1.0, 1.0, 1.0)
    vignette: float = 0.0
    noise: float = 0.0


DEFAULT_LOOK = Look()
"""The look of the first drive (and of the pipeline's rendered scene); the built-in
scenes are in :mod:`perception.scenes`."""


def _sample(tex: np.ndarray, a: np.ndarray, b: np.ndarray, scale: float) -> np.ndarray:
    n = tex.shape[0]
    i = np.floor(a / scale * n).astype(np.int64) % n
    j = np.floor(b / scale * n).astype(np.int64) % n
    return tex[i, j]


def _box_hits(origin: np.ndarray, d: np.ndarray, b: Building) -> tuple[np.ndarray, np.ndarray]:
    """Slab test of rays ``origin + t d`` (``d`` ``[N, 3]``) against a box.

    Returns ``(t_enter [N], axis [N])``; ``t_enter`` is inf where the ray misses.
    """
    lo = np.array([b.x0, b.y0, 0.0])
    hi = np.array([b.x1, b.y1, b.height])
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1 = (lo - origin) * inv
        t2 = (hi - origin) * inv
    tmin = np.fmin(t1, t2)
    tmax = np.fmax(t1, t2)
    # Rays parallel to a slab: inside -> (-inf, inf), outside -> miss.
    par = d == 0
    inside = (origin >= lo) & (origin <= hi)
    tmin = np.where(par, np.where(inside, -np.inf, np.inf), tmin)
    tmax = np.where(par, np.where(inside, np.inf, -np.inf), tmax)
    t_enter = tmin.max(axis=1)
    axis = tmin.argmax(axis=1)
    t_exit = tmax.min(axis=1)
    hit = (t_enter <= t_exit) & (t_enter > 1e-9)
    return np.where(hit, t_enter, np.inf), axis


def _box_pixels(cam: PinholeCamera, pose: np.ndarray, b: Building) -> np.ndarray | None:
    """Flat indices of the pixels a box can cover (its corners' bounding rectangle).

    Returns all pixels when some corner is behind the camera, None when the box is out of view.
    """
    xs, ys, zs = (b.x0, b.x1), (b.y0, b.y1), (0.0, b.height)
    corners = np.array([[x, y, z] for x in xs for y in ys for z in zs])
    uv, front = project_points(cam, pose, corners)
    n = cam.width * cam.height
    if not front.any():  # the whole box is behind the image plane
        return None
    if not front.all():
        return np.arange(n)
    u0, v0 = np.floor(uv.min(axis=0)).astype(int) - 1
    u1, v1 = np.ceil(uv.max(axis=0)).astype(int) + 1
    u0, v0 = max(u0, 0), max(v0, 0)
    u1, v1 = min(u1, cam.width - 1), min(v1, cam.height - 1)
    if u0 > u1 or v0 > v1:
        return None
    vv, uu = np.mgrid[v0 : v1 + 1, u0 : u1 + 1]
    return (vv * cam.width + uu).ravel()


def render_frame(
    scene: Scene,
    camera: PinholeCamera | GroundRays,
    pose: np.ndarray | Sequence[float],
    haze_distance: float = 80.0,
    look: Look = DEFAULT_LOOK,
) -> RenderedFrame:
    """Render one frame of the scene from a robot pose.

    Args:
        scene: The scene.
        camera: The camera, or its precomputed :class:`~perception.camera.GroundRays`
            (without ``max_range``).
        pose: Robot pose ``(x, y, yaw)``.
        haze_distance: Distance (metres) of the exponential haze toward the horizon.
        look: Textures, tints, sky, light and sensor (:class:`Look`).

    Returns:
        The :class:`RenderedFrame`.
    """
    rays = camera if isinstance(camera, GroundRays) else ground_rays(camera)
    cam = rays.camera
    pose = np.asarray(pose, dtype=float)
    h, w = rays.valid.shape
    x, y, yaw = pose
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    d = (cam.rays() @ rot.T).reshape(-1, 3)
    origin = rot @ cam.position + np.array([x, y, 0.0])

    # Ground: same intersection as the projection.
    gpts = robot_to_map(rays.points, pose).reshape(-1, 2)
    ground = rays.valid.reshape(-1)
    t_ground = np.where(ground, -origin[2] / np.where(ground, d[:, 2], -1.0), np.inf)

    t_bld = np.full(h * w, np.inf)
    axis_bld = np.zeros(h * w, dtype=np.int64)
    for b in scene.buildings:
        sel = _box_pixels(cam, pose, b)
        if sel is None:
            continue
        t_b, ax = _box_hits(origin, d[sel], b)
        closer = t_b < t_bld[sel]
        t_bld[sel] = np.where(closer, t_b, t_bld[sel])
        axis_bld[sel] = np.where(closer, ax, axis_bld[sel])
    is_bld = t_bld < t_ground
    is_ground = ground & ~is_bld
    is_sky = ~is_bld & ~is_ground

    classes = np.full(h * w, SKY, dtype=np.int64)
    classes[is_bld] = BUILDING
    grid = scene.grid
    row, col, inside = grid.world_to_cell(gpts)
    in_map = is_ground & inside
    classes[is_ground & ~inside] = UNLABELED
    classes[in_map] = np.asarray(scene.terrain)[row[in_map], col[in_map]]
    cells = np.where(in_map, row * grid.cols + col, -1)

    rgb = np.zeros((h * w, 3))
    tex = _textures()
    for cls, (tname, tint, contrast) in look.ground.items():
        sel = is_ground & (classes == cls)
        if not sel.any():
            continue
        scale = scene.texture_scale.get(cls, 2.0)
        v = _sample(tex[tname], gpts[sel, 1], gpts[sel, 0], scale)
        rgb[sel] = np.asarray(tint) * (1.0 + contrast * v)[:, None]
    if is_bld.any():
        p = origin + t_bld[is_bld, None] * d[is_bld]
        ax = axis_bld[is_bld]
        along = np.where(ax == 0, p[:, 1], p[:, 0])  # wall coordinate
        v = _sample(tex["brick"], -p[:, 2], along, 3.0)
        shade = np.select([ax == 0, ax == 1], [0.85, 0.65], 1.0)  # roofs brightest
        rgb[is_bld] = np.asarray(look.brick_tint) * (shade * (1.0 + 0.25 * v))[:, None]
    if is_sky.any():
        ds = d[is_sky]
        elev = np.arctan2(ds[:, 2], np.hypot(ds[:, 0], ds[:, 1]))
        k = np.clip(elev / 0.6, 0.0, 1.0)[:, None]
        rgb[is_sky] = (1 - k) * np.asarray(look.sky[0]) + k * np.asarray(look.sky[1])
    # Distance haze on ground and buildings.
    dist = np.where(is_bld, t_bld, np.where(is_ground, t_ground, 0.0)) * np.linalg.norm(d, axis=1)
    fog = (1.0 - np.exp(-dist / float(haze_distance)))[:, None]
    solid = (is_bld | is_ground)[:, None]
    rgb = np.where(solid, (1 - fog) * rgb + fog * np.asarray(look.haze), rgb)
    if look.light != (1.0, 1.0, 1.0) or look.vignette or look.noise:
        rgb = rgb * np.asarray(look.light)
        vv, uu = np.mgrid[0:h, 0:w]
        r2 = ((uu - w / 2) / (w / 2)) ** 2 + ((vv - h / 2) / (h / 2)) ** 2
        rgb = rgb * (1.0 - look.vignette * r2.reshape(-1, 1) / 2.0)
        seed = [int(abs(v) * 1000) % (2**31) for v in pose]
        rgb = rgb + look.noise * np.random.default_rng(seed).standard_normal(rgb.shape)
    rgb8 = (np.clip(rgb, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8).reshape(h, w, 3)
    return RenderedFrame(rgb8, classes.reshape(h, w), pose.copy(), cells.reshape(h, w))


def render_drive(
    scene: Scene, camera: PinholeCamera, poses: np.ndarray, look: Look = DEFAULT_LOOK
) -> tuple[np.ndarray, np.ndarray]:
    """Render a drive.

    Args:
        scene: The scene.
        camera: The camera.
        poses: ``[N, 3]`` robot poses.
        look: Textures, tints, sky, light and sensor.

    Returns:
        ``(rgb [N, h, w, 3] uint8, classes [N, h, w] int64)``.
    """
    poses = np.asarray(poses, dtype=float)
    if poses.ndim != 2 or poses.shape[1] != 3:
        raise ValueError(f"poses must be [N, 3], got shape {poses.shape}")
    rays = ground_rays(camera)
    frames = [render_frame(scene, rays, p, look=look) for p in poses]
    rgb = (
        np.stack([f.rgb for f in frames])
        if frames
        else np.zeros((0, camera.height, camera.width, 3), np.uint8)
    )
    cls = (
        np.stack([f.classes for f in frames])
        if frames
        else np.zeros((0, camera.height, camera.width), int)
    )
    return rgb, cls


def drive_poses(waypoints: np.ndarray, step: float) -> np.ndarray:
    """Poses every ``step`` metres along a polyline, heading along the current segment.

    Args:
        waypoints: ``[P, 2]`` map-frame points (P >= 2, consecutive points distinct).
        step: Spacing in metres (> 0).

    Returns:
        ``[N, 3]`` poses ``(x, y, yaw)``, the last at the final waypoint.
    """
    wp = np.asarray(waypoints, dtype=float)
    if wp.ndim != 2 or wp.shape[1] != 2 or len(wp) < 2:
        raise ValueError(f"waypoints must be [P >= 2, 2], got shape {wp.shape}")
    if not (np.isfinite(step) and step > 0):
        raise ValueError(f"step must be positive, got {step}")
    seg = np.diff(wp, axis=0)
    length = np.hypot(seg[:, 0], seg[:, 1])
    if np.any(length == 0):
        raise ValueError("consecutive waypoints must differ")
    cum = np.concatenate([[0.0], np.cumsum(length)])
    s = np.arange(0.0, cum[-1], step)
    s = np.append(s, cum[-1]) if cum[-1] - s[-1] > 1e-9 else s
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    frac = (s - cum[k]) / length[k]
    xy = wp[k] + frac[:, None] * seg[k]
    yaw = np.arctan2(seg[k, 1], seg[k, 0])
    return np.column_stack([xy, yaw])


class TerrainDrive(NamedTuple):
    """A per-terrain piece of a drive (one terrain's demonstration for refinement, §9.2).

    Attributes:
        terrain: Terrain index (the class id of a terrain in ``TERRAIN_CLASSES``).
        poses: ``[T, 3]`` poses on that terrain.
    """

    terrain: int
    poses: np.ndarray


def terrain_demonstrations(
    scene: Scene, poses: np.ndarray, trim: int = 0, min_length: int = 1
) -> list[TerrainDrive]:
    """Split a drive into runs of poses over one terrain (the per-terrain demonstrations).

    Args:
        scene: The scene.
        poses: ``[N, 3]`` poses (on the map).
        trim: Poses dropped at both ends of each run (to stay clear of terrain borders).
        min_length: Shortest run kept (after trimming).

    Returns:
        The runs, in drive order; poses over non-terrain cells are skipped.
    """
    poses = np.asarray(poses, dtype=float)
    row, col, inside = scene.grid.world_to_cell(poses[:, :2])
    if not np.all(inside):
        raise ValueError("every pose must be on the map")
    ter = np.asarray(scene.terrain)[row, col]
    out = []
    start = 0
    for i in range(1, len(ter) + 1):
        if i == len(ter) or ter[i] != ter[start]:
            if ter[start] in TERRAIN_CLASSES:
                a, b = start + trim, i - trim
                if b - a >= max(1, min_length):
                    out.append(TerrainDrive(int(ter[start]), poses[a:b]))
            start = i
    return out
