"""Camera model and ground-plane projection against hand-computed rays (§9.1, 9.6)."""

import math
import subprocess
import sys

import numpy as np
import pytest

from perception.camera import (
    MapGrid,
    PinholeCamera,
    far_band,
    ground_rays,
    pixel_cells,
    pixel_ground_points,
    project_labels,
    project_points,
    project_stream,
    robot_to_map,
)


def down_camera(h=2.0, **kw):
    # 5 x 4 image, f = 2 px, principal point at the centre pixel (2, 1.5).
    return PinholeCamera(5, 4, 2.0, 2.0, 2.0, 1.5, mount_height=h, pitch=math.pi / 2, **kw)


def test_straight_down_rays_hand_computed():
    cam = down_camera(h=2.0)
    rays = ground_rays(cam)
    assert rays.valid.all()
    for v in range(4):
        for u in range(5):
            # Looking down, the image top points forward (+x), image left points left (+y):
            # x = (cy - v) / fy * h, y = (cx - u) / fx * h.
            expected = ((1.5 - v) / 2.0 * 2.0, (2.0 - u) / 2.0 * 2.0)
            np.testing.assert_allclose(rays.points[v, u], expected, atol=1e-12)


def test_straight_down_with_mount_offset_and_pose():
    cam = down_camera(h=1.0, mount_x=0.5, mount_y=-0.25)
    pts, valid = pixel_ground_points(cam, (10.0, 20.0, math.pi / 2))
    assert valid.all()
    # Principal-point-adjacent pixel (u=2, v=1.5 is not a pixel) -> use u=2, v=1:
    # robot frame x = 0.5 + (1.5 - 1)/2 * 1 = 0.75, y = -0.25 + 0 = -0.25.
    # Yaw 90 deg: map = (10 - y, 20 + x) = (10.25, 20.75).
    np.testing.assert_allclose(pts[1, 2], (10.25, 20.75), atol=1e-12)


@pytest.mark.parametrize("pitch_deg", [10.0, 25.0, 40.0])
def test_known_pitch_hand_computed(pitch_deg):
    th = math.radians(pitch_deg)
    fx, fy, cx, cy, h = 50.0, 40.0, 31.5, 23.5, 1.5
    cam = PinholeCamera(64, 48, fx, fy, cx, cy, mount_height=h, pitch=th)
    rays = ground_rays(cam)
    s, c = math.sin(th), math.cos(th)
    for v in (0, 5, 23, 24, 47):
        for u in (0, 10, 31, 63):
            xc, yc = (u - cx) / fx, (v - cy) / fy
            denom = s + c * yc  # downward component of the ray
            if denom <= 0:
                assert not rays.valid[v, u]
                continue
            t = h / denom
            assert rays.valid[v, u]
            np.testing.assert_allclose(rays.points[v, u], (t * (c - s * yc), -t * xc), rtol=1e-10)
    # Principal ray: distance h / tan(pitch) straight ahead.
    centre = PinholeCamera(3, 3, 10.0, 10.0, 1.0, 1.0, mount_height=h, pitch=th)
    np.testing.assert_allclose(ground_rays(centre).points[1, 1], (h / math.tan(th), 0.0))
    # Horizon row: pixels with v <= cy - fy tan(pitch) do not project.
    v_h = cy - fy * math.tan(th)
    np.testing.assert_allclose(cam.horizon_row(), v_h)
    rows = np.arange(48)
    np.testing.assert_array_equal(rays.valid[:, 31], rows > v_h)


@pytest.mark.parametrize(
    "pitch_deg, h, n_seg, span, max_range",
    [(15.0, 1.0, 150, 1.0, 12.0), (22.0, 0.6, 150, 2.0, 12.0), (10.0, 1.4, 60, 0.5, 6.0)],
)
def test_far_band_against_a_loop_over_rows(pitch_deg, h, n_seg, span, max_range):
    th = math.radians(pitch_deg)
    fx = fy = 70.0
    cam = PinholeCamera(96, 72, fx, fy, 48.0, 35.5, mount_height=h, pitch=th)
    s, c = math.sin(th), math.cos(th)

    def dist(v):  # range of the centre column's ground point, 0 past the last row
        if v >= cam.height:
            return 0.0
        yc = (v - cam.cy) / fy
        return h * (c - s * yc) / (s + c * yc) if s + c * yc > 1e-12 else math.inf

    size = max(round(math.sqrt(96 * 72 / n_seg)), 1)
    top = next(v for v in range(cam.height) if dist(v) <= max_range)
    r1 = next((v for v in range(top, cam.height) if dist(v) - dist(v + size) <= span), cam.height)
    want = (max(top - (size + 1) // 2, 0), r1)
    assert far_band(cam, max_range, n_seg, span) == want
    assert want[1] > want[0] + 1
    # looking up: no ground within range
    assert far_band(PinholeCamera(96, 72, fx, fy, 48.0, 80.0, mount_height=h), 5.0, 60) is None
    with pytest.raises(ValueError, match="span"):
        far_band(cam, max_range, n_seg, 0.0)


def test_level_camera_upper_half_is_sky_and_yawed_camera_looks_left():
    cam = PinholeCamera(4, 4, 2.0, 2.0, 1.5, 1.5, mount_height=1.0)
    rays = ground_rays(cam)
    assert not rays.valid[:2].any() and rays.valid[2:].all()
    left = PinholeCamera(
        3, 3, 1.0, 1.0, 1.0, 1.0, mount_height=1.0, pitch=math.pi / 4, yaw=math.pi / 2
    )
    np.testing.assert_allclose(ground_rays(left).points[1, 1], (0.0, 1.0), atol=1e-12)


def test_max_range_drops_far_points():
    cam = PinholeCamera(64, 48, 50.0, 50.0, 31.5, 23.5, mount_height=1.5, pitch=0.2)
    full = ground_rays(cam)
    near = ground_rays(cam, max_range=5.0)
    dist = np.hypot(full.points[..., 0], full.points[..., 1])
    np.testing.assert_array_equal(near.valid, full.valid & (dist <= 5.0))
    assert np.isnan(near.points[~near.valid]).all()


def test_robot_to_map_rotation():
    out = robot_to_map(np.array([[1.0, 0.0], [0.0, 2.0]]), (1.0, -1.0, math.pi / 2))
    np.testing.assert_allclose(out, [[1.0, 0.0], [-1.0, -1.0]], atol=1e-12)


def test_grid_world_to_cell_and_centres():
    g = MapGrid(3, 4, 0.5, origin_x=-1.0, origin_y=2.0)
    row, col, inside = g.world_to_cell(
        np.array([[-1.0, 2.0], [0.99, 3.49], [1.0, 2.0], [-1.01, 2.2], [np.nan, 2.0]])
    )
    np.testing.assert_array_equal(inside, [True, True, False, False, False])
    np.testing.assert_array_equal(row[:2], [0, 2])
    np.testing.assert_array_equal(col[:2], [0, 3])
    np.testing.assert_allclose(g.cell_centers()[2, 3], (0.75, 3.25))


def test_pixel_cells_straight_down():
    cam = down_camera(h=2.0)
    g = MapGrid(4, 4, 1.0, origin_x=-2.0, origin_y=-2.0)
    cells = pixel_cells(cam, (0.0, 0.0, 0.0), g)
    # Pixel (u=0, v=0): point (1.5, 2.0) -> y = 2.0 is outside [-2, 2): -1.
    assert cells[0, 0] == -1
    # Pixel (u=4, v=3): point (-1.5, -2.0) -> col floor(0.5) = 0, row 0.
    assert cells[3, 4] == 0
    # Pixel (u=1, v=1): (0.5, 1.0) -> col 2, row 3 -> 14.
    assert cells[1, 1] == 3 * 4 + 2


def test_project_labels_counts_and_accumulation():
    cam = down_camera(h=2.0)
    g = MapGrid(2, 2, 2.0, origin_x=-2.0, origin_y=-2.0)
    labels = np.arange(20).reshape(4, 5) % 3
    labels[0, 1] = -1  # ignored
    counts = project_labels(labels, cam, (0.0, 0.0, 0.0), g, 3)
    cells = pixel_cells(cam, (0.0, 0.0, 0.0), g)
    assert counts.shape == (3, 2, 2) and counts.dtype == np.int64
    keep = (cells >= 0) & (labels >= 0)
    assert counts.sum() == keep.sum()
    for m in range(3):
        expected = np.bincount(cells[keep & (labels == m)], minlength=4).reshape(2, 2)
        np.testing.assert_array_equal(counts[m], expected)
    # A cell can hold several labels.
    assert ((counts > 0).sum(axis=0) > 1).any()
    # Frames accumulate; the input is not modified.
    before = counts.copy()
    twice = project_labels(labels, cam, (0.0, 0.0, 0.0), g, 3, counts=counts)
    np.testing.assert_array_equal(twice, 2 * before)
    np.testing.assert_array_equal(counts, before)
    stream = project_stream(np.stack([labels, labels]), np.zeros((2, 3)), cam, g, 3)
    np.testing.assert_array_equal(stream, twice)


def test_project_labels_rejects_bad_input():
    cam = down_camera()
    g = MapGrid(4, 4, 1.0)
    with pytest.raises(ValueError, match="shape"):
        project_labels(np.zeros((3, 3), int), cam, (0, 0, 0), g, 2)
    with pytest.raises(ValueError, match="out of range"):
        project_labels(np.full((4, 5), 5), cam, (0, 0, 0), g, 2)
    with pytest.raises(ValueError, match="integer"):
        project_labels(np.zeros((4, 5)), cam, (0, 0, 0), g, 2)
    with pytest.raises(ValueError, match="pose"):
        project_labels(np.zeros((4, 5), int), cam, (0, 0), g, 2)
    with pytest.raises(ValueError, match="finite"):
        project_labels(np.zeros((4, 5), int), cam, (0, np.nan, 0), g, 2)
    with pytest.raises(ValueError):
        PinholeCamera(4, 4, -1.0, 1.0, 0, 0)
    with pytest.raises(ValueError):
        PinholeCamera(4, 4, 1.0, 1.0, 0, 0, mount_height=0.0)
    with pytest.raises(ValueError):
        MapGrid(0, 3, 1.0)
    with pytest.raises(ValueError):
        MapGrid(3, 3, 0.0)


def test_forward_projection_round_trip():
    cam = PinholeCamera.from_fov(64, 48, 70.0, mount_height=1.3, mount_x=0.2, pitch=0.3, yaw=0.1)
    pose = (3.0, -2.0, 0.7)
    pts, valid = pixel_ground_points(cam, pose)
    v, u = np.nonzero(valid)
    xyz = np.column_stack([pts[v, u], np.zeros(len(u))])
    uv, in_front = project_points(cam, pose, xyz)
    assert in_front.all()
    np.testing.assert_allclose(uv, np.column_stack([u, v]), atol=1e-7)


def test_perception_never_imports_jax_or_engine():
    code = (
        "import sys, perception, perception.render, perception.simulate;"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('jax', 'rabrl_jax', 'jaxlib')];"
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
