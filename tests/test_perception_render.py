"""Synthetic scene renderer (§9.6): ground truth against the projection."""

import math

import numpy as np
import pytest

from perception.camera import MapGrid, PinholeCamera, pixel_cells
from perception.classes import BUILDING, GRASS, GRAVEL, ROAD, SKY, TERRAIN_CLASSES, UNLABELED
from perception.render import (
    Building,
    Scene,
    drive_poses,
    render_drive,
    render_frame,
    terrain_demonstrations,
)
from perception.scenes import default_camera, default_drive, default_scene


@pytest.fixture(scope="module")
def scene():
    return default_scene()


@pytest.fixture(scope="module")
def camera():
    return default_camera(96, 72)


def test_frame_outputs(scene, camera):
    f = render_frame(scene, camera, (5.0, 6.0, 0.0))
    assert f.rgb.shape == (72, 96, 3) and f.rgb.dtype == np.uint8
    assert f.classes.shape == (72, 96) and f.classes.min() >= 0 and f.classes.max() <= 5
    # Looking east over grass: grass at the bottom, sky at the top, buildings on the horizon.
    assert (f.classes[-1] == GRASS).all()
    assert (f.classes[0] == SKY).all()
    assert (f.classes == BUILDING).any()
    # Sky rows lie above the horizon.
    assert f.classes[: int(camera.horizon_row()) - 1].max() in (SKY, BUILDING)


def test_ground_truth_matches_projection(scene, camera):
    # Every terrain pixel projects onto a map cell of its own class.
    for pose in default_drive()[::60]:
        f = render_frame(scene, camera, pose)
        cells = pixel_cells(camera, pose, scene.grid)
        terr = np.isin(f.classes, TERRAIN_CLASSES)
        assert terr.any()
        assert (cells[terr] >= 0).all()
        np.testing.assert_array_equal(scene.terrain.ravel()[cells[terr]], f.classes[terr])
        np.testing.assert_array_equal(f.cells[terr], cells[terr])


def test_building_occludes_ground_and_outside_is_unlabeled():
    grid = MapGrid(40, 40, 0.5)
    terrain = np.full(grid.shape, ROAD)
    sc = Scene(terrain, grid, (Building(12.0, 8.0, 14.0, 12.0, 3.0),))
    cam = PinholeCamera.from_fov(40, 30, 60.0, mount_height=1.0, pitch=math.radians(5))
    f = render_frame(sc, cam, (8.0, 10.0, 0.0))  # facing the wall 4 m ahead
    assert f.classes[15, 20] == BUILDING
    assert f.classes[-1, 20] == ROAD
    # Facing away from the map from its west edge: the far ground is outside the map.
    g = render_frame(sc, cam, (0.5, 10.0, math.pi))
    assert (g.classes == UNLABELED).any() and not (g.classes == BUILDING).any()


def test_texture_is_fixed_in_world_coordinates(scene):
    # The same ground point seen from two poses has nearly the same colour (haze aside).
    cam = PinholeCamera.from_fov(64, 48, 60.0, mount_height=1.2, pitch=math.pi / 2)
    a = render_frame(scene, cam, (10.0, 5.0, 0.0), haze_distance=1e9)
    b = render_frame(scene, cam, (10.0, 5.0, 0.0), haze_distance=1e9)
    np.testing.assert_array_equal(a.rgb, b.rgb)
    # Looking down with the image top forward: after driving 4 pixel footprints forward,
    # the ground seen at row v is seen at row v + 4.
    step = 1.2 / cam.fy  # ground metres per pixel row
    c = render_frame(scene, cam, (10.0 + 4 * step, 5.0, 0.0), haze_distance=1e9)
    diff = np.abs(a.rgb[:-4].astype(int) - c.rgb[4:].astype(int)).mean()
    other = np.abs(a.rgb[4:].astype(int) - c.rgb[:-4].astype(int)).mean()
    assert diff < 2.0 < other


def test_render_drive_and_demonstrations(scene):
    cam = default_camera(32, 24)
    poses = default_drive()
    rgb, cls = render_drive(scene, cam, poses[::100])
    assert rgb.shape == (len(poses[::100]), 24, 32, 3) and cls.shape == rgb.shape[:3]
    demos = terrain_demonstrations(scene, poses, trim=2)
    assert [d.terrain for d in demos] == [GRASS, GRAVEL, ROAD]
    for d in demos:
        r, c, _ = scene.grid.world_to_cell(d.poses[:, :2])
        assert (scene.terrain[r, c] == d.terrain).all()


def test_drive_poses():
    p = drive_poses(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]), 0.25)
    assert len(p) == 9
    np.testing.assert_allclose(p[-1, :2], (1.0, 1.0))
    np.testing.assert_allclose(p[:4, 2], 0.0)
    np.testing.assert_allclose(p[4:8, 2], math.pi / 2)
    steps = np.hypot(*np.diff(p[:, :2], axis=0).T)
    np.testing.assert_allclose(steps, 0.25)
    with pytest.raises(ValueError):
        drive_poses(np.array([[0.0, 0.0]]), 0.1)
    with pytest.raises(ValueError):
        drive_poses(np.array([[0.0, 0.0], [0.0, 0.0]]), 0.1)


def test_scene_validation():
    grid = MapGrid(4, 4, 1.0)
    with pytest.raises(ValueError):
        Scene(np.zeros((3, 4), dtype=int), grid)
    with pytest.raises(ValueError):
        Scene(np.full((4, 4), SKY), grid)
    with pytest.raises(ValueError):
        Building(1.0, 1.0, 0.0, 2.0, 1.0)


def test_building_culling_matches_brute_force(scene, camera, monkeypatch):
    import perception.render as render

    poses = default_drive()[::45]
    culled = [render_frame(scene, camera, p) for p in poses]
    n = camera.width * camera.height
    monkeypatch.setattr(render, "_box_pixels", lambda cam, pose, b: np.arange(n))
    for p, c in zip(poses, culled, strict=True):
        full = render_frame(scene, camera, p)
        np.testing.assert_array_equal(full.classes, c.classes)
        np.testing.assert_array_equal(full.rgb, c.rgb)
