"""Bags as a ROS user meets them (§9.6): several cameras, poses only in TF, late odometry,
several pose topics, killed and truncated recordings. Each case checks what the user sees."""

from __future__ import annotations

import re

import numpy as np
import pytest

from perception.bags import DamagedBagError, camera_info_for, open_bag
from rabrl_jax.cli import main as cli_main

pytest.importorskip("rosbags")

from bag_writers import BASE, Bag, make_active, mcap_file  # noqa: E402

W, H = 16, 12
IMG, INFO = "sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo"
ODOM, TF = "nav_msgs/msg/Odometry", "tf2_msgs/msg/TFMessage"


def _rgb(k: int) -> np.ndarray:
    return np.random.default_rng(k).integers(0, 256, (H, W, 3), dtype=np.uint8)


def _rgbd_bag(path, kind="mcap", n=5):
    with Bag(path, kind) as b:
        for k in range(n):
            ns = BASE + k * 10**8
            b.write("/camera/color/camera_info", INFO, ns, b.camera_info(ns, W, H, 20.0, 7.5))
            b.write("/camera/depth/camera_info", INFO, ns, b.camera_info(ns, W, H, 11.0, 7.5))
            b.write("/camera/color/image_raw", IMG, ns, b.rgb_image(ns, _rgb(k)))
            depth = np.full((H, 2 * W), 7, dtype=np.uint8)
            b.write(
                "/camera/depth/image_rect_raw", IMG, ns, b.image(ns, depth, "16UC1", W, H, 2 * W)
            )
            b.write("/odom", ODOM, ns, b.odometry(ns, 0.1 * k, 0.0, 0.0))
    return path


def _yamls(tmp_path) -> list:
    (tmp_path / "cam.yaml").write_text("mount_height: 1.0\npitch_deg: 15\n")
    (tmp_path / "t.yaml").write_text("terrains: {road: [[0.0, 0.3]]}\n")
    return ["--camera", tmp_path / "cam.yaml", "--terrains", tmp_path / "t.yaml"]


def _cli(capsys, *argv):
    code = cli_main(["pipeline", *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


def _errors(err: str) -> list[str]:
    """The lines of stderr that are not the ``[ t s] ...`` progress notes."""
    return [line for line in err.splitlines() if not re.match(r"\[ *[0-9.]+ s\] ", line)]


def test_several_cameras_pick_the_image_namespace(tmp_path):
    bag = _rgbd_bag(tmp_path / "rgbd")
    with pytest.raises(ValueError, match=r"several image topics .*choose one with --image-topic"):
        open_bag(bag)
    src = open_bag(bag, image_topic="/camera/color/image_raw")
    assert src.camera_info_topic == "/camera/color/camera_info" and src.camera.fx == 20.0
    assert len(list(src.frames())) == 5
    src = open_bag(bag, image_topic="/camera/depth/image_rect_raw")
    assert src.camera_info_topic == "/camera/depth/camera_info" and src.camera.fx == 11.0
    src = open_bag(
        bag, image_topic="/camera/color/image_raw", camera_info_topic="/camera/depth/camera_info"
    )
    assert src.camera.fx == 11.0
    infos = ["/zed/left/camera_info", "/zed/right/camera_info"]
    assert camera_info_for("/zed/left/image_rect_color/compressed", infos) == infos[0]
    assert camera_info_for("/zed/right/image_raw", infos) == infos[1]
    assert camera_info_for("/other/image", infos) is None
    assert camera_info_for("/other/image", infos[:1]) == infos[0]


def test_several_cameras_cli_says_which_flag(tmp_path, capsys):
    bag = _rgbd_bag(tmp_path / "rgbd")
    (tmp_path / "cam.yaml").write_text("mount_height: 1.0\npitch_deg: 15\n")
    (tmp_path / "t.yaml").write_text("terrains: {road: [[0.0, 0.3]]}\n")
    code, _, err = _cli(
        capsys, bag, "--camera", tmp_path / "cam.yaml", "--terrains", tmp_path / "t.yaml"
    )
    assert code == 2 and err.count("\n") == 1
    assert err.startswith("rabrl pipeline: error: the bag has several image topics")
    assert "--image-topic" in err


def _tf_bag(path, kind="ros1", with_map=True, odom_from=0.0):
    """map -> odom (a fixed offset, 1 Hz), odom -> base_link (moving, 10 Hz), a static camera."""
    mo = (1.0, 2.0, 0.3)
    with Bag(path, kind) as b:
        static = [("base_link", "camera_link", 0.2, 0.0, 1.0, 0.0)]
        b.write("/tf_static", TF, BASE, b.tf(BASE, static))
        for k in range(31):
            ns = BASE + k * 10**8
            t = k / 10
            if t >= odom_from:
                b.write("/tf", TF, ns, b.tf(ns, [("odom", "base_link", t, 0.0, 0.0, 0.1 * t)]))
            if with_map and k % 10 == 0:
                b.write("/tf", TF, ns, b.tf(ns, [("map", "odom", *mo[:2], 0.0, mo[2])]))
        for k in range(6):
            ns = BASE + 50_000_000 + k * 5 * 10**8 // 2
            b.write("/cam/image", IMG, ns, b.rgb_image(ns, _rgb(k)))
    return path, mo


def test_poses_only_in_tf(tmp_path):
    bag, (dx, dy, th) = _tf_bag(tmp_path / "tf_only.bag")
    src = open_bag(bag)
    assert src.pose_source == "TF map -> odom -> base_link"
    frames = list(src.frames())
    assert len(frames) == 6
    for f in frames:
        t = f.time
        want = [dx + np.cos(th) * t, dy + np.sin(th) * t, th + 0.1 * t]
        np.testing.assert_allclose(f.pose, want, atol=1e-9)
    # another chain on request; an unknown frame names the transforms there are
    src = open_bag(bag, tf="odom:base_link")
    f = next(src.frames())
    np.testing.assert_allclose(f.pose, [f.time, 0.0, 0.1 * f.time], atol=1e-9)
    with pytest.raises(
        ValueError, match=r"no chain map -> \.\.\. -> base_footprint.*odom -> base_link"
    ):
        open_bag(bag, tf="map:base_footprint")
    with pytest.raises(ValueError, match="--tf must be WORLD:ROBOT"):
        open_bag(bag, tf="map")
    bag2, _ = _tf_bag(tmp_path / "odom_only.bag", with_map=False)
    assert open_bag(bag2).pose_source == "TF odom -> base_link"


def test_pose_with_covariance_and_several_pose_topics(tmp_path):
    path = tmp_path / "amcl"
    with Bag(path, "sqlite3") as b:
        for k in range(4):
            ns = BASE + k * 10**8
            b.write("/cam/image", IMG, ns, b.rgb_image(ns, _rgb(k)))
            b.write(
                "/amcl_pose",
                "geometry_msgs/msg/PoseWithCovarianceStamped",
                ns,
                b.pose_cov(ns, k, 2 * k, 0.1),
            )
            b.write("/odom", ODOM, ns, b.odometry(ns, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match=r"several pose topics \['/amcl_pose', '/odom'\].*--tf"):
        open_bag(path)
    src = open_bag(path, pose_topic="/amcl_pose")
    poses = np.stack([f.pose for f in src.frames()])
    np.testing.assert_allclose(poses, [[k, 2 * k, 0.1] for k in range(4)], atol=1e-9)


def _drive_bag(path, n=8, odom_from=1.0):
    """Images at 5 Hz from the bag's start; odometry only from ``odom_from`` seconds."""
    from perception.scenes import default_camera

    cam = default_camera(32, 24)
    with Bag(path, "sqlite3") as b:
        b.write("/cam/camera_info", INFO, BASE, b.camera_info(BASE, 32, 24, cam.fx, cam.cx))
        for k in range(n):
            ns = BASE + k * 2 * 10**8
            img = np.zeros((24, 32, 3), dtype=np.uint8)
            img[12:] = (90, 140, 60) if k % 2 else (120, 120, 120)
            img[:12] = (150, 190, 240)
            b.write("/cam/image", IMG, ns, b.rgb_image(ns, img))
            if k * 0.2 >= odom_from - 1e-9:
                b.write("/odom", ODOM, ns, b.odometry(ns, 0.5 * k, 0.0, 0.0))
    return path


def test_late_odometry_intervals_count_from_the_bag_start(tmp_path, capsys):
    bag = _drive_bag(tmp_path / "late")
    (tmp_path / "cam.yaml").write_text("mount_height: 1.0\npitch_deg: 20\n")
    (tmp_path / "t.yaml").write_text("terrains: {road: [[0.0, 0.5]], grass: [[1.0, 1.5]]}\n")
    code, out, err = _cli(
        capsys,
        bag,
        "--camera",
        tmp_path / "cam.yaml",
        "--terrains",
        tmp_path / "t.yaml",
        "--small",
        "--out",
        tmp_path / "out",
    )
    assert code == 2 and len(_errors(err)) == 1 and out == ""
    assert (
        "error: terrain 'road': interval [0, 0.5] s holds no frame (the frames with a pose cover "
        "0.8-1.4 s from the bag's start)" in err
    )
    assert "camera info /cam/camera_info" in err and "poses from topic /odom" in err
    assert "pass 1: 4 frames (4 without a pose, 0 skipped by --every)" in err


def test_frame_window_options(tmp_path):
    src = open_bag(_drive_bag(tmp_path / "w", n=10, odom_from=0.0))
    assert [round(f.time, 3) for f in src.frames(every=3)] == [0.0, 0.6, 1.2, 1.8]
    assert [round(f.time, 3) for f in src.frames(start=0.5, end=1.1)] == [0.6, 0.8, 1.0]
    assert len(list(src.frames(max_frames=4))) == 4
    assert src.duration == pytest.approx(1.8)


def _plain_bag(path, n=40):
    with Bag(path, "ros1", compression="lz4", chunk=4000) as b:
        for k in range(n):
            ns = BASE + k * 10**8
            b.write("/cam/image", IMG, ns, b.rgb_image(ns, _rgb(k)))
            b.write("/odom", ODOM, ns, b.odometry(ns, 0.1 * k, 0.0, 0.0))
    return path


def test_tf_given_for_a_bag_without_tf_names_its_pose_topics(tmp_path):
    """'--tf map:base_link' on a bag with /odom and no /tf said 'no pose: no PoseStamped ...
    topic, and no /tf', as if the bag had no pose topic; a malformed --tf is named first."""
    bag = _plain_bag(tmp_path / "plain.bag", n=3)
    with pytest.raises(ValueError, match=r"--tf map:base_link: the bag has no /tf .its pose "):
        open_bag(bag, tf="map:base_link")
    with pytest.raises(ValueError, match="--tf must be WORLD:ROBOT"):
        open_bag(bag, tf="map")


def test_killed_recording_bag_active(tmp_path, capsys):
    full = _plain_bag(tmp_path / "run.bag")
    active = make_active(full, tmp_path / "run.bag.active")
    code, _, err = _cli(capsys, active, *_yamls(tmp_path))
    assert code == 2 and err.count("\n") == 1
    assert "is a recording that was not closed (rosbag record was killed)" in err
    assert f"`rosbag reindex {active}`" in err and "--salvage" in err and "(80 messages)" in err
    assert f"keeps the original as {tmp_path / 'run.bag.orig.active'}" in err
    src = open_bag(active, salvage=True)
    assert src.salvaged and src.pose_source == "topic /odom (nav_msgs/msg/Odometry)"
    frames = list(src.frames())
    assert len(frames) == 40
    np.testing.assert_array_equal(frames[7].image, _rgb(7))


def test_reindexed_bag_active_is_read_by_its_content(tmp_path):
    """`rosbag reindex X.bag.active` rewrites the file in place: the name stays, the index is
    back, and the bag reads as any other; a killed one is still refused by its content."""
    import shutil

    full = _plain_bag(tmp_path / "run.bag")
    fixed = tmp_path / "fixed.bag.active"
    shutil.copy(full, fixed)
    src = open_bag(fixed)
    assert not src.salvaged
    frames = list(src.frames())
    assert len(frames) == 40
    np.testing.assert_array_equal(frames[7].image, _rgb(7))
    killed = make_active(full, tmp_path / "killed.bag")  # the name says nothing
    with pytest.raises(DamagedBagError, match="not closed.*killed.orig.bag"):
        open_bag(killed)


def test_truncated_bag_and_mcap(tmp_path, capsys):
    full = _plain_bag(tmp_path / "run.bag")
    cut = tmp_path / "cut.bag"
    data = full.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    with pytest.raises(DamagedBagError, match=r"damaged or missing index.*rosbag reindex"):
        open_bag(cut)
    n = len(list(open_bag(cut, salvage=True).frames()))
    assert 10 < n < 40

    folder = _rgbd_bag(tmp_path / "rgbd", "mcap", n=30)
    mc = mcap_file(folder)
    data = mc.read_bytes()
    bare = tmp_path / "cut.mcap"
    bare.write_bytes(data[: int(len(data) * 0.6)])
    mc.write_bytes(data[: int(len(data) * 0.6)])
    for path in (bare, folder):
        code, _, err = _cli(capsys, path, *_yamls(tmp_path))
        assert code == 2 and err.count("\n") == 1, err
        assert "truncated or damaged MCAP file" in err and "mcap recover" in err
        assert "--salvage" in err
    src = open_bag(bare, image_topic="/camera/color/image_raw", salvage=True)
    frames = list(src.frames())
    assert 5 < len(frames) < 30
    np.testing.assert_array_equal(frames[3].image, _rgb(3))


def test_grey_images_that_cannot_separate_terrains_stop_early(tmp_path, capsys):
    """mono8 footage where the terrains look alike: a message that says why, exit 2."""
    from perception.scenes import default_camera

    cam = default_camera(32, 24)
    path = tmp_path / "mono.bag"
    rng = np.random.default_rng(0)
    with Bag(path, "ros1") as b:
        b.write("/cam/camera_info", INFO, BASE, b.camera_info(BASE, 32, 24, cam.fx, cam.cx))
        for k in range(8):
            ns = BASE + k * 2 * 10**8
            grey = (120 + rng.integers(-3, 4, (24, 32))).astype(np.uint8)
            b.write("/cam/image_mono", IMG, ns, b.image(ns, grey, "mono8", 32, 24, 32))
            b.write("/odom", ODOM, ns, b.odometry(ns, 0.5 * k, 0.0, 0.0))
    assert open_bag(path).grey
    (tmp_path / "cam.yaml").write_text("mount_height: 1.0\npitch_deg: 20\n")
    (tmp_path / "t.yaml").write_text("terrains: {road: [[0.0, 0.7]], grass: [[0.8, 1.4]]}\n")
    code, out, err = _cli(
        capsys, path, "--camera", tmp_path / "cam.yaml", "--terrains", tmp_path / "t.yaml",
        "--small", "--out", tmp_path / "out",
    )  # fmt: skip
    assert code == 2 and len(_errors(err)) == 1, err
    assert "the labels USSL learned do not separate the terrains" in err
    assert "The images are grey (mono)" in err and "pass 1: 8 frames" in err


def test_second_drive_bag_and_accuracy_score(tmp_path):
    from perception.scenes import second_scene
    from rabrl_jax.experiments.pipeline.rendered_bag import terrain_accuracy, write_second_drive
    from rabrl_jax.experiments.pipeline.scene import true_terrain

    bag, cam_yaml, _ = write_second_drive(tmp_path, frames=4, size=(32, 24))
    src = open_bag(bag)
    assert src.camera_info_topic == "/front/camera_info" and src.camera.width == 32
    assert len(list(src.frames())) == 4
    # the score of the true terrain map is 1, of a map with road and grass swapped 0 there
    truth, _ = true_terrain(second_scene(), (16, 64), 4.0)
    names = ["grass", "gravel", "road"]
    phi = np.stack([(truth == c).astype(float) for c in range(3)], axis=-1)
    phi[:, :4] = 0.0  # unseen cells do not count
    acc = terrain_accuracy(phi, names, 1.0)
    assert acc["right"] == 1.0 and acc["seen"] == 16 * 60
    swapped = terrain_accuracy(phi, ["road", "gravel", "grass"], 1.0)
    assert swapped["per_terrain"]["gravel"] == 1.0 and swapped["per_terrain"]["road"] == 0.0


def test_terrain_intervals_by_hand():
    from rabrl_jax.experiments.pipeline.rendered_bag import terrain_intervals

    ter = np.array([0] * 7 + [1] * 8 + [0] * 2)
    times = 0.5 * np.arange(len(ter))
    # frames 0-6 less 2 at each end: 2-4; frames 7-14: 9-12; frames 15-16 are too short
    got = terrain_intervals(ter, times, ["x", "y"])
    assert got == {"x": [[1.0, 2.0]], "y": [[4.5, 6.0]]}
    assert terrain_intervals(ter, times, ["x", "y"], trim=0) == {
        "x": [[0.0, 3.0]],
        "y": [[3.5, 7.0]],
    }


@pytest.fixture(scope="module")
def small_second_drive(tmp_path_factory):
    from rabrl_jax.experiments.pipeline.rendered_bag import write_second_drive

    return write_second_drive(tmp_path_factory.mktemp("drive2"), frames=30, size=(32, 24))


def _band_config():
    from dataclasses import replace

    from rabrl_jax.experiments.pipeline.config import bag_config

    return replace(
        bag_config(True), fine_span=1.0, max_above=0.8, min_evidence=1.0,
        adopt_within=float("inf"), adopt_mapped=False,
    )  # fmt: skip


def test_far_band_labelling_and_labels_above_the_horizon(small_second_drive):
    """Pass 2 labels the camera's far band on finer superpixels; each label's share of
    pixels above the horizon is a share, and labels above max_above are kept from adoption."""
    from dataclasses import replace

    from perception.camera import MapGrid, far_band, ground_rays
    from rabrl_jax.experiments.pipeline.bag import (
        BagOptions,
        read_stream,
        refine_options,
        second_pass,
    )

    bag, cam_yaml, _ = small_second_drive
    cfg, opts = _band_config(), BagOptions()
    src, camera, fp = read_stream(bag, cam_yaml, opts, cfg, lambda m: None, 12.0)
    band = far_band(camera, 12.0, cfg.ussl.n_segments, 1.0)
    assert band is not None and fp.model.config.fine_rows == band
    grid = MapGrid(40, 80, 0.5, -10.0, -20.0)
    rays = ground_rays(camera, 12.0)
    counts, _, _, above = second_pass(src, opts, fp.model, rays, grid, {0}, len(fp.times))
    assert above.shape == (fp.model.n_labels,) and counts.shape[0] == fp.model.n_labels
    ok = ~np.isnan(above)
    assert ok.any() and np.all((above[ok] >= 0) & (above[ok] <= 1))
    ro = refine_options(cfg, fp.model, above)
    np.testing.assert_array_equal(ro["no_adopt"], np.nan_to_num(above, nan=1.0) > 0.8)
    assert "no_adopt" not in refine_options(cfg, fp.model)
    assert ro["adopt_z"] is None
    assert refine_options(replace(cfg, adopt_z=3.0), fp.model, above)["adopt_z"] == 3.0


@pytest.mark.slow
def test_far_band_run_reports_every_label_purity(tmp_path):
    from rabrl_jax.experiments.pipeline.bag import run_bag
    from rabrl_jax.experiments.pipeline.rendered_bag import write_second_drive

    bag, cam_yaml, terr = write_second_drive(tmp_path, frames=30, size=(48, 36))
    res = run_bag(tmp_path / "out", bag, camera_yaml=cam_yaml, terrains_yaml=terr,
                  config=_band_config(), figures=False)  # fmt: skip
    assert all("purity %" in row for row in res.evidence_table)
    assert "purity %" in (tmp_path / "out" / "summary.md").read_text()
