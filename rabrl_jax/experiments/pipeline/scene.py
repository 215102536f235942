"""The rendered drive of the pipeline: scene, drive, frames, hidden cost, expert (§10)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perception.camera import MapGrid, PinholeCamera
from perception.classes import GRASS, GRAVEL, N_CLASSES, ROAD, TERRAIN_CLASSES
from perception.evidence import poses_to_cells
from perception.render import Building, Scene, drive_poses, render_drive, terrain_demonstrations
from perception.scenes import default_camera
from rabrl_jax.experiments.pipeline.config import HIDDEN_COST, PipelineConfig

__all__ = [
    "RenderedStream",
    "hidden_cost",
    "pipeline_drive",
    "pipeline_scene",
    "planning_runs",
    "render_stream",
    "reward_demonstrations",
    "true_terrain",
]


def pipeline_scene(resolution: float = 0.25) -> Scene:
    """The pipeline's 48 m x 36 m scene: a road network over grass, and two gravel fields.

    A road band across the map (``y`` about 22-26 m) and a road south from it (``x`` 30-34
    m); a gravel field south-west of the junction (``x`` 3-26 m, ``y`` 8-16 m) and one in
    the north-east corner; grass elsewhere. Two buildings on the west edge and a building
    row beyond the east edge. Routes from the south to the north must pass the gravel field
    (east of it on grass, or on the road).
    """
    grid = MapGrid(int(round(36 / resolution)), int(round(48 / resolution)), resolution)
    c = grid.cell_centers()
    xx, yy = c[..., 0], c[..., 1]
    y_road = 22.0 + 0.6 * np.sin(xx / 5.0)
    road = ((yy >= y_road) & (yy < y_road + 4.0)) | ((xx >= 30.0) & (xx < 34.0) & (yy < y_road))
    gravel = ((xx >= 3.0) & (xx < 26.0 + 0.8 * np.sin(yy / 2.0)) & (yy >= 8.0) & (yy < 16.0)) | (
        (xx >= 37.0) & (yy >= 29.0)
    )
    terrain = np.where(road, ROAD, np.where(gravel, GRAVEL, GRASS)).astype(np.int64)
    buildings = (
        Building(0.5, 28.0, 2.5, 34.0, 4.0),
        Building(0.5, 0.5, 2.5, 5.0, 3.0),
        Building(60.0, -20.0, 70.0, 60.0, 12.0),
    )
    return Scene(terrain, grid, buildings)


def pipeline_drive(step: float = 0.25) -> np.ndarray:
    """A serpentine drive over :func:`pipeline_scene` that crosses every terrain."""
    wp = np.array(
        [
            [5.0, 4.0],
            [44.0, 4.0],
            [44.0, 12.0],
            [5.0, 12.0],
            [5.0, 24.0],
            [44.0, 24.0],
            [44.0, 32.0],
            [6.0, 32.0],
        ]
    )
    return drive_poses(wp, step)


@dataclass(frozen=True, eq=False)
class RenderedStream:
    """The rendered drive (stage 1).

    Attributes:
        scene: The scene.
        grid: The projection grid (``map_resolution``).
        camera: The camera.
        frame_poses: ``[N, 3]`` poses of the rendered frames.
        rgb: ``[N, h, w, 3]`` uint8 frames.
        gt: ``[N, h, w]`` ground-truth classes.
        demo_cells: Per-terrain demonstrations, ``[T_i, 2]`` cells of ``grid`` each.
        demo_terrains: The terrain index of each demonstration.
    """

    scene: Scene
    grid: MapGrid
    camera: PinholeCamera
    frame_poses: np.ndarray
    rgb: np.ndarray
    gt: np.ndarray
    demo_cells: list[np.ndarray]
    demo_terrains: list[int]


def render_stream(cfg: PipelineConfig, scene: Scene | None = None) -> RenderedStream:
    """Render the drive and cut its per-terrain demonstrations (stage 1)."""
    scene = pipeline_scene() if scene is None else scene
    sg = scene.grid
    factor = cfg.map_resolution / sg.resolution
    grid = MapGrid(
        int(np.ceil(sg.rows / factor)),
        int(np.ceil(sg.cols / factor)),
        cfg.map_resolution,
        sg.origin_x,
        sg.origin_y,
    )
    camera = default_camera(*cfg.size)
    poses = pipeline_drive(0.25)
    idx = np.unique(np.linspace(0, len(poses) - 1, int(cfg.frames)).round().astype(int))
    rgb, gt = render_drive(scene, camera, poses[idx])
    demos = terrain_demonstrations(scene, poses, trim=4, min_length=4)
    return RenderedStream(
        scene=scene,
        grid=grid,
        camera=camera,
        frame_poses=poses[idx],
        rgb=rgb,
        gt=gt,
        demo_cells=[poses_to_cells(d.poses, grid) for d in demos],
        demo_terrains=[TERRAIN_CLASSES.index(d.terrain) for d in demos],
    )


def true_terrain(scene: Scene, grid_shape: tuple[int, int], factor: float) -> tuple:
    """Majority terrain class and passable mask of the scene on the MDP grid."""
    t = np.asarray(scene.terrain)
    fp = scene.footprint()
    f = int(round(factor))
    hh, ww = grid_shape
    lab = np.full((hh * f, ww * f), -1)
    lab[: t.shape[0], : t.shape[1]] = t
    blocked = np.ones((hh * f, ww * f), dtype=bool)
    blocked[: t.shape[0], : t.shape[1]] = fp
    lb = lab.reshape(hh, f, ww, f).transpose(0, 2, 1, 3).reshape(hh, ww, f * f)
    counts = np.stack([(lb == c).sum(-1) for c in range(N_CLASSES)], axis=-1)
    major = counts.argmax(-1)
    passable = ~blocked.reshape(hh, f, ww, f).any(axis=(1, 3))
    return major, passable


def hidden_cost(terrain: np.ndarray, passable: np.ndarray) -> np.ndarray:
    """The demonstrator's hidden cost map (road 1, grass 4, gravel 40; obstacles inf)."""
    cost = np.full(terrain.shape, 10.0)
    for c, v in HIDDEN_COST.items():
        cost[terrain == c] = v
    return np.where(passable, cost, np.inf)


def _cell(x: float, y: float, res: float) -> tuple[int, int]:
    return int(np.floor(y / res)), int(np.floor(x / res))


def reward_demonstrations(cost: np.ndarray, res: float) -> list[np.ndarray]:
    """Three least-cost demonstrations on the hidden cost (stage 6), in cells.

    Road to road across the junction (the road, not the diagonal over grass and gravel);
    grass to grass in the north-west (no road nearby: grass is the only way); and from
    south of the gravel field to north of it (around the field on grass).
    """
    from rabrl_jax.nav.planning import plan

    pairs = [
        ((6.0, 24.0), (32.0, 2.0)),
        ((5.0, 30.0), (30.0, 33.0)),
        ((10.0, 5.0), (12.0, 19.0)),
    ]
    return [plan(cost, _cell(*a, res), _cell(*b, res)) for a, b in pairs]


def planning_runs(
    terrain: np.ndarray, passable: np.ndarray, n: int, seed: int
) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """``n`` (start, goal) cell pairs drawn from the seed: a start on the grass south of the
    gravel field, a goal on the grass in the north-west."""
    rng = np.random.default_rng([seed, 10])
    h, w = terrain.shape
    rows, cols = np.indices((h, w))
    inner = (rows > 1) & (rows < h - 2) & (cols > 1) & (cols < w - 2) & passable
    south = np.flatnonzero(
        (terrain == GRASS) & inner & (rows < 0.18 * h) & (cols > 0.15 * w) & (cols < 0.55 * w)
    )
    north = np.flatnonzero((terrain == GRASS) & inner & (rows > 0.78 * h) & (cols < 0.7 * w))
    if south.size == 0 or north.size == 0:
        raise ValueError("the scene has no grass start or goal cells for the planning runs")
    out = []
    for _ in range(int(n)):
        a, b = rng.choice(south), rng.choice(north)
        out.append(((int(a // w), int(a % w)), (int(b // w), int(b % w))))
    return out
