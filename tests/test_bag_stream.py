"""Long bags: frames are streamed with bounded memory, USSL is fitted window by window."""

from __future__ import annotations

import time
import tracemalloc

import numpy as np
import pytest

from perception.bags import open_bag
from perception.ussl import (
    ColourTextureFeatures,
    StreamFitter,
    USSLConfig,
    fit_model,
    fit_stream,
)

pytest.importorskip("rosbags")

from bag_writers import BASE, Bag  # noqa: E402


def _frames(n, h=24, w=32):
    out = []
    for t in range(n):
        img = np.zeros((h, w, 3), dtype=np.uint8)
        border = w // 2 + (t % 5) - 2
        rng = np.random.default_rng(t)
        img[:, :border] = (60, 150, 50) + rng.integers(-25, 25, (h, border, 3))
        img[:, border:] = (150, 140, 130) + rng.integers(-25, 25, (h, w - border, 3))
        out.append(img)
    return out


@pytest.mark.parametrize("n", [3, 4, 7, 9])
def test_streamed_fit_equals_batch_fit(n):
    """n < p (one short window), n == p, and streams whose last window is added at the end."""
    frames = _frames(n)
    cfg = USSLConfig(n_segments=20, window=4)
    batch = fit_stream(frames, cfg)
    model, count, _ = fit_model(iter(frames), cfg)
    assert count == n
    np.testing.assert_array_equal(model.features, batch.model.features)
    np.testing.assert_array_equal(model.sizes, batch.model.sizes)


def test_stream_fitter_holds_one_window():
    cfg = USSLConfig(n_segments=12, window=4)
    f = StreamFitter(cfg, ColourTextureFeatures())
    for img in _frames(30, 12, 16):
        f.add_image(img)
        assert len(f.buffer) <= 4
    model, local, _ = f.finish()
    assert local.node_model == () and len(local.starts) == 14 and model.n_labels >= 1


def _long_bag(path, n, h=48, w=64):
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    with Bag(path, "ros1") as b:
        for k in range(n):
            ns = BASE + k * 33_333_333
            b.write("/cam/image_raw", "sensor_msgs/msg/Image", ns, b.rgb_image(ns, img))
            b.write("/odom", "nav_msgs/msg/Odometry", ns, b.odometry(ns, 0.01 * k, 0.0, 0.0))
    return path, h * w * 3


def test_long_bag_streams_with_bounded_memory(tmp_path):
    """750 frames of 128x96 (27.6 MB decoded): streaming them never holds more than a few."""
    n = 750
    path, frame_bytes = _long_bag(tmp_path / "long.bag", n, 96, 128)
    src = open_bag(path)
    assert src.image_count == n
    tracemalloc.start()
    t0 = time.perf_counter()
    seen = 0
    for f in src.frames():
        seen += 1
        assert f.image.shape == (96, 128, 3)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert seen == n
    total = n * frame_bytes
    print(
        f"streamed {n} frames ({total / 1e6:.1f} MB decoded) in {time.perf_counter() - t0:.1f} s,"
    )
    print(f"peak traced memory {peak / 1e6:.2f} MB")
    assert peak < 8e6 < total / 3


@pytest.mark.slow
def test_long_bag_two_passes_peak_memory(tmp_path):
    """Both passes of the bag pipeline (USSL fit, then label + project) on 1000 frames of
    96x72 (20.7 MB decoded): the peak traced memory does not grow with the stream."""
    from perception.camera import MapGrid, ground_rays
    from rabrl_jax import experiments
    from rabrl_jax.experiments.pipeline.bag import BagOptions, read_stream, second_pass

    exp = experiments.pipeline
    cfg = exp.default_config(small=True)
    stream = exp.render_stream(cfg)
    n, dt = 1000, 0.05
    path = tmp_path / "long.bag"
    with Bag(path, "ros1") as b:
        for k in range(n):
            i = k % len(stream.rgb)
            ns = BASE + int(k * dt * 1e9)
            x, y, yaw = stream.frame_poses[i]
            b.write("/cam/image_raw", "sensor_msgs/msg/Image", ns, b.rgb_image(ns, stream.rgb[i]))
            b.write("/pose", "geometry_msgs/msg/PoseStamped", ns, b.pose_stamped(ns, x, y, yaw))
    cam = stream.camera
    (tmp_path / "cam.yaml").write_text(
        f"width: {cam.width}\nheight: {cam.height}\nfx: {cam.fx}\nfy: {cam.fy}\n"
        f"cx: {cam.cx}\ncy: {cam.cy}\nmount_height: {cam.mount_height}\npitch: {cam.pitch}\n"
    )
    opts = BagOptions()
    tracemalloc.start()
    t0 = time.perf_counter()
    src, camera, fp = read_stream(path, tmp_path / "cam.yaml", opts, cfg, lambda m: None)
    grid = MapGrid(36, 48, 1.0)
    rays = ground_rays(camera, 12.0)
    counts, shown, _, above = second_pass(src, opts, fp.model, rays, grid, {0}, n)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    total = n * stream.rgb[0].nbytes
    print(
        f"{len(fp.times)} frames ({total / 1e6:.1f} MB decoded), both passes in "
        f"{time.perf_counter() - t0:.1f} s, peak traced memory {peak / 1e6:.1f} MB"
    )
    assert len(fp.times) == n and counts.sum() > 0 and shown.shape[0] == 1
    assert peak < 16e6 < total  # measured: 11.6 MB at 1000 frames
