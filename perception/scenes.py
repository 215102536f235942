"""The built-in rendered scenes, drives and cameras (§9.6).

The first drive (:func:`default_scene`, :func:`default_drive`, :func:`default_camera`, seen
with :data:`perception.render.DEFAULT_LOOK`) gives the tables of the perception experiments;
the second (:func:`second_scene`, :func:`second_drive`, :func:`second_camera`, seen with
:data:`EVENING_LOOK`) is footage of another look for the bag path.
"""

from __future__ import annotations

import numpy as np

from perception.camera import MapGrid, PinholeCamera
from perception.classes import GRASS, GRAVEL, ROAD, UNLABELED
from perception.render import Building, Look, Scene, drive_poses

__all__ = [
    "EVENING_LOOK",
    "default_camera",
    "default_drive",
    "default_scene",
    "second_camera",
    "second_drive",
    "second_scene",
]

EVENING_LOOK = Look(
    ground={
        GRASS: ("blades", (0.42, 0.47, 0.20), 0.40),
        GRAVEL: ("pebbles", (0.50, 0.47, 0.44), 0.35),
        ROAD: ("asphalt", (0.36, 0.35, 0.36), 0.12),
        UNLABELED: ("blades", (0.38, 0.30, 0.20), 0.30),
    },
    brick_tint=(0.55, 0.52, 0.48),
    sky=((0.95, 0.78, 0.60), (0.45, 0.50, 0.70)),
    haze=(0.85, 0.72, 0.60),
    light=(1.05, 0.90, 0.72),
    vignette=0.35,
    noise=0.025,
)
"""The second drive's look: other textures (procedural, not the photographs), dry grass,
evening light with a warm cast, vignetting and sensor noise."""


def default_scene(resolution: float = 0.25) -> Scene:
    """A 48 m x 36 m map: grass, gravel and road bands with wavy borders, and buildings.

    Grass for ``y < ~12``, gravel for ``~12 <= y < ~24``, road above; three buildings on
    the map's edges, and a long building row beyond the east edge on the horizon.
    """
    grid = MapGrid(int(round(36 / resolution)), int(round(48 / resolution)), resolution)
    c = grid.cell_centers()
    xx, yy = c[..., 0], c[..., 1]
    b1 = 12.0 + 1.2 * np.sin(xx / 4.0)
    b2 = 24.0 + 1.0 * np.sin(xx / 5.0 + 1.0)
    terrain = np.where(yy < b1, GRASS, np.where(yy < b2, GRAVEL, ROAD)).astype(np.int64)
    buildings = (
        Building(43.5, 1.0, 47.5, 9.0, 6.0),
        Building(0.5, 15.0, 2.5, 21.0, 4.0),
        Building(43.5, 27.0, 47.5, 35.0, 8.0),
        Building(60.0, -20.0, 70.0, 60.0, 12.0),
    )
    return Scene(terrain, grid, buildings)


def default_drive(step: float = 0.25) -> np.ndarray:
    """A serpentine drive over the default scene: grass east, gravel west, road east."""
    wp = np.array([[3.0, 6.0], [40.0, 6.0], [40.0, 18.0], [6.0, 18.0], [6.0, 30.0], [40.0, 30.0]])
    return drive_poses(wp, step)


def default_camera(width: int = 640, height: int = 480) -> PinholeCamera:
    """The renderer's robot camera: 75 degree horizontal FOV, 1.2 m high, pitched 12 deg."""
    return PinholeCamera.from_fov(
        width, height, 75.0, mount_height=1.2, mount_x=0.3, pitch=np.deg2rad(12.0)
    )


def second_scene(resolution: float = 0.25) -> Scene:
    """A second test drive's ground: 64 m x 16 m, road, then grass, then gravel ahead.

    A road band (``y`` 6-10 m) for ``x < 22`` with grass north of it and gravel south; grass
    across for ``22 <= x < 42``; gravel beyond, with wavy borders, and two pale buildings.
    Meant to be seen with :data:`EVENING_LOOK` and :func:`second_camera`.
    """
    grid = MapGrid(int(round(16 / resolution)), int(round(64 / resolution)), resolution)
    c = grid.cell_centers()
    xx, yy = c[..., 0], c[..., 1]
    x1 = 22.0 + 1.5 * np.sin(yy / 2.5)
    x2 = 42.0 + 1.5 * np.sin(yy / 3.0 + 1.0)
    road = (xx < x1) & (yy >= 6.0 + 0.4 * np.sin(xx / 3.0)) & (yy < 10.0)
    terrain = np.where(xx < x1, np.where(yy >= 8.0, GRASS, GRAVEL), GRASS)
    terrain = np.where(road, ROAD, np.where(xx >= x2, GRAVEL, terrain)).astype(np.int64)
    buildings = (Building(10.0, 14.5, 16.0, 16.0, 3.0), Building(50.0, 0.0, 56.0, 1.2, 4.0))
    return Scene(terrain, grid, buildings)


def second_drive(frames: int = 120) -> np.ndarray:
    """``[frames, 3]`` poses of a forward drive along :func:`second_scene`: road, grass,
    gravel, with a gentle weave."""
    x = np.linspace(2.0, 61.0, int(frames))
    y = 8.0 + 0.8 * np.sin(x / 6.0)
    yaw = np.arctan2(0.8 / 6.0 * np.cos(x / 6.0), 1.0)
    return np.stack([x, y, yaw], axis=1)


def second_camera(width: int = 160, height: int = 120) -> PinholeCamera:
    """The second drive's camera: lower (0.6 m), wider (90 degrees), pitched 20 degrees."""
    return PinholeCamera.from_fov(
        width, height, 90.0, mount_height=0.6, mount_x=0.2, pitch=np.deg2rad(20.0)
    )
