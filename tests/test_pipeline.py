"""End-to-end test of the combined pipeline (§10): rendered images to planned paths."""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import io
import re

import numpy as np
import pytest

from rabrl_jax import experiments
from rabrl_jax.cli.commands import pipeline as cmd


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rabrl")
    sub = p.add_subparsers(dest="command")
    cmd.add_parser(sub)
    return p


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("pipeline")
    args = _parser().parse_args(["pipeline", "rendered", "--small", "--out", str(out)])
    assert args.run is cmd.run
    so, se = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
        assert args.run(args) == 0
    (out / "captured_stdout.txt").write_text(so.getvalue())
    (out / "captured_stderr.txt").write_text(se.getvalue())
    return out


def test_progress_notes_go_to_stderr(small_run):
    """The ``[ t s] ...`` notes are progress (stderr), the summary is the result (stdout)."""
    out = (small_run / "captured_stdout.txt").read_text()
    err = (small_run / "captured_stderr.txt").read_text()
    assert re.search(r"^\[ *[0-9.]+ s\] rendered \d+ frames", err, re.M), err[:500]
    assert not re.search(r"^\[ *[0-9.]+ s\] ", out, re.M), out[:500]
    assert out.strip()


def test_small_pipeline_writes_everything(small_run, capsys):
    for name in ("weights", "hausdorff", "segmentation", "label_counts", "label_evidence"):
        assert (small_run / f"{name}.md").is_file() and (small_run / f"{name}.csv").is_file()
    for name in ("summary.md", "segmentation.png", "paths.png"):
        assert (small_run / name).stat().st_size > 0
    h = _rows(small_run / "hausdorff.csv")
    assert [r["model"] for r in h] == ["rabrl", "maxent"]
    for r in h:
        vals = [float(r[k]) for k in ("best_m", "median_m", "worst_m")]
        assert 0 <= vals[0] <= vals[1] <= vals[2] and np.isfinite(float(r["mean_m"]))
        assert len(r["runs"].split(",")) == 3


def test_small_pipeline_road_is_best(small_run):
    rows = {r["model"]: r for r in _rows(small_run / "weights.csv")}
    for model in ("rabrl", "maxent"):
        w = {k: float(v) for k, v in rows[model].items() if k != "model"}
        assert {"road", "grass", "gravel"} <= set(w)
        assert w["road"] > w["grass"] and w["road"] > w["gravel"], (model, w)
        assert w["grass"] >= w["gravel"], (model, w)
    # RABRL: every unmapped label gets the lowest weight of W
    w = {k: float(v) for k, v in rows["rabrl"].items() if k != "model"}
    for k, v in w.items():
        if k.startswith("unmapped"):
            assert v == -2.0


def test_small_pipeline_segmentation_tables(small_run):
    seg = _rows(small_run / "segmentation.csv")
    assert seg[0]["model"].startswith("USSL")
    n0 = int(seg[0]["labels"])
    assert n0 >= 3
    for r in seg[1:]:
        assert int(r["labels"]) < n0  # refinement merges labels
        assert 0 < float(r["pixels_kept"]) <= 1
    counts = _rows(small_run / "label_counts.csv")
    assert {float(r["epsilon"]) for r in counts} == {0.8, 0.4, 0.2}


def test_pipeline_command_errors(tmp_path):
    p = _parser()
    args = p.parse_args(["pipeline", str(tmp_path / "missing.bag"), "--out", str(tmp_path)])
    with pytest.raises(FileNotFoundError, match="no such bag"):
        cmd.run(args)
    args = p.parse_args(["pipeline", "rendered", "--frames", "1"])
    with pytest.raises(ValueError, match="--frames"):
        cmd.run(args)
    bag = tmp_path / "x.bag"
    bag.write_bytes(b"")
    args = p.parse_args(["pipeline", str(bag)])
    with pytest.raises(ValueError, match="--camera"):
        cmd.run(args)
    args = p.parse_args(["pipeline", str(bag), "--frames", "10"])
    with pytest.raises(ValueError, match="--frames is for the rendered drive; for a bag use"):
        cmd.run(args)
    for extra in (["--camera", "x.yaml"], ["--terrains", "t.yaml", "--every", "2"]):
        args = p.parse_args(["pipeline", "rendered", *extra])
        with pytest.raises(ValueError, match=f"{extra[0]}.*for a ROS bag only"):
            cmd.run(args)
    for flag, value, what in (
        ("--every", "0", "--every"),
        ("--max-frames", "1", "--max-frames"),
        ("--alpha", "0", r"--alpha must be in \(0, 1\]"),
    ):
        args = p.parse_args(["pipeline", str(bag), flag, value, "--camera", "c", "--terrains", "t"])
        with pytest.raises(ValueError, match=what):
            cmd.run(args)


def test_reward_basis_and_helpers():
    exp = experiments.pipeline
    from perception.refine import refine_labels

    # 4 labels: 0 -> terrain 0, 1 -> terrain 1, 2 and 3 unmapped (3 never on the map)
    ev = np.array([[5.0, 0.0], [0.0, 5.0], [0.0, 0.0], [0.0, 0.0]])
    ref = refine_labels(ev, 0.8)
    shares = np.zeros((4, 4, 4))
    shares[0, :2] = 1.0
    shares[1, 2:, :2] = 1.0
    shares[2, 2:, 2:] = 1.0
    phi, un = exp.reward_basis(shares, ref, 2, max_unmapped=2)
    assert phi.shape == (2, 2, 3) and un == [2]
    np.testing.assert_allclose(phi[..., 0], [[1, 1], [0, 0]])
    np.testing.assert_allclose(phi[..., 2], [[0, 0], [0, 1]])
    with pytest.raises(ValueError, match="frames"):
        exp.PipelineConfig(frames=1)


def test_segmentation_figure_lists_every_channel_and_has_a_title(tmp_path):
    from perception.refine import refine_labels
    from rabrl_jax.experiments.pipeline.figures import figure_segmentation

    # 14 labels: 3 per terrain (mapped), 1 noisy (discarded), 7 unmapped: 10 channels
    ev = np.zeros((14, 3))
    for j in range(3):
        ev[3 * j : 3 * j + 3, j] = 4.0
    ev[9] = 1.0
    ref = refine_labels(ev, 0.8)
    assert ref.n_channels == 3 + 4 and ref.discarded[9]
    labels = np.arange(14).repeat(4).reshape(1, 8, 7)
    rgb = np.zeros((1, 8, 7, 3), np.uint8)
    drawn = figure_segmentation(
        tmp_path / "s.png", rgb, None, labels, ref, 14, ["road", "grass", "gravel"]
    )
    assert (tmp_path / "s.png").stat().st_size > 0
    assert "Segmentation" in drawn["title"]
    assert drawn["panels"] == ["frame", "USSL (14 labels)", "refined (7 channels)"]  # no truth
    refined = drawn["legends"]["all 7 refined channels"]
    assert refined == ["road", "grass", "gravel"] + [f"unmapped L{m}" for m in range(10, 14)] + [
        "discarded"
    ]
    assert drawn["legends"]["USSL labels in these frames"] == [f"L{m}" for m in range(14)]


def test_terrain_map_figure_counts_each_cells_strongest_channel(tmp_path):
    from rabrl_jax.experiments.pipeline.figures import figure_terrain_map

    # 3x4 cells, channels mud, road, "unmapped L5": hand-counted strongest channel per cell
    phi = np.zeros((3, 4, 3))
    phi[0, :2] = (0.6, 0.4, 0.0)  # mud x2
    phi[1, :3] = (0.2, 0.3, 0.5)  # unmapped x3
    phi[2, 1] = (0.0, 1.0, 0.0)  # road x1; the other 6 cells never seen
    track = np.array([[0.5, 0.5], [1.5, 1.0], [3.0, 2.5]])
    drawn = figure_terrain_map(
        tmp_path / "m.png",
        phi,
        ["mud", "road", "unmapped L5"],
        ["road", "mud", "sand"],
        0.5,
        (-1.0, 2.0),
        track,
        [("road", track[:2]), ("mud", track[:0])],
    )
    assert (tmp_path / "m.png").stat().st_size > 0
    assert drawn["cells"] == {
        "road": 1,
        "mud": 2,
        "sand": 0,
        "label without a terrain (unknown)": 3,
        "never seen": 6,
    }
    assert drawn["legend"][:3] == ["road", "mud", "sand"] and "never seen" in drawn["legend"]


def test_bag_terrain_colours_follow_their_names():
    """A bag's terrains take the colour their names say (grass green, water blue), each
    further terrain of one family a shade of its own, a name of no family a palette colour;
    none is the unknown grey. The built-in terrains keep the ground-truth classes' colours."""
    from rabrl_jax.experiments.pipeline.figures import (
        CLASS_COLOURS,
        UNMAPPED_COLOUR,
        terrain_colours,
    )

    names = ["Dry Grass", "clover", "pond water", "tarmac road", "leaf litter", "xyzzy"]
    rgb = terrain_colours(names).astype(int)
    r, g, b = rgb.T
    assert g[0] > r[0] and g[0] > b[0] and g[1] > r[1] and g[1] > b[1]  # greens
    assert not np.array_equal(rgb[0], rgb[1])  # two shades of one family
    assert b[2] > r[2] and b[2] > g[2]  # water blue
    assert b[3] > r[3] and r[4] > b[4]  # slate road, brown litter
    assert len({tuple(c) for c in rgb}) == len(names)
    assert not any(np.array_equal(c, UNMAPPED_COLOUR) for c in rgb)
    np.testing.assert_array_equal(terrain_colours(["grass", "road"]), CLASS_COLOURS[[0, 2]])


@pytest.mark.slow
def test_default_pipeline_ranks_road_grass_gravel(tmp_path):
    exp = experiments.pipeline
    res = exp.run(tmp_path, figures=False)
    for model in ("rabrl", "maxent"):
        w = dict(zip(res.channels, res.weights[model], strict=True))
        assert w["road"] > w["grass"] > w["gravel"], (model, w)
    assert all(n < res.n_labels for n in res.refined_channels.values())


def _write_drive_bag(path, rgb, poses, dt):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    t = store.types
    base = 1_700_000_000 * 10**9
    with Writer(path, version=9) as w:
        ci = w.add_connection("/cam/image", "sensor_msgs/msg/Image", typestore=store)
        cp = w.add_connection("/pose", "geometry_msgs/msg/PoseStamped", typestore=store)
        for k, (img, (x, y, yaw)) in enumerate(zip(rgb, poses, strict=True)):
            ns = base + int(round(k * dt * 1e9))
            hdr = t["std_msgs/msg/Header"](
                stamp=t["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                frame_id="map",
            )
            pose = t["geometry_msgs/msg/Pose"](
                position=t["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
                orientation=t["geometry_msgs/msg/Quaternion"](
                    x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2))
                ),
            )
            msg = t["geometry_msgs/msg/PoseStamped"](header=hdr, pose=pose)
            w.write(cp, ns, store.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped"))
            h, wd = img.shape[:2]
            im = t["sensor_msgs/msg/Image"](
                header=hdr,
                height=h,
                width=wd,
                encoding="rgb8",
                is_bigendian=0,
                step=wd * 3,
                data=np.ascontiguousarray(img).reshape(-1),
            )
            w.write(ci, ns, store.serialize_cdr(im, "sensor_msgs/msg/Image"))


def _write_camera_yaml(path, cam):
    """The camera of a rendered stream as a ``--camera`` YAML file."""
    import yaml

    keys = ("fx", "fy", "cx", "cy", "mount_height", "mount_x", "pitch")
    doc = {"width": cam.width, "height": cam.height} | {k: float(getattr(cam, k)) for k in keys}
    path.write_text(yaml.safe_dump(doc))
    return path


def _write_terrain_plan(path, scene, poses, dt):
    """A ``--terrains`` YAML file: the time intervals of the drive on one terrain (from the
    terrain under each frame's pose), the longest road interval as the reward demonstration."""
    import yaml

    r, c, _ = scene.grid.world_to_cell(poses[:, :2])
    ter = np.asarray(scene.terrain)[r, c]
    names = {0: "grass", 1: "gravel", 2: "road"}
    terrains: dict[str, list] = {n: [] for n in names.values()}
    start = 0
    for k in range(1, len(ter) + 1):
        if k == len(ter) or ter[k] != ter[start]:
            terrains[names[int(ter[start])]].append(
                [float(start * dt - 0.01), float((k - 1) * dt + 0.01)]
            )
            start = k
    road = max(terrains["road"], key=lambda iv: iv[1] - iv[0])
    plan = {
        "terrains": terrains,
        "reward_demos": [road],
        "map": {"resolution": 1.0, "origin": [0.0, 0.0], "size": [36, 48]},
    }
    path.write_text(yaml.safe_dump(plan))
    return path


def test_bag_pipeline_round_trip(tmp_path):

    pytest.importorskip("rosbags")
    exp = experiments.pipeline
    cfg = exp.default_config(small=True)
    stream = exp.render_stream(cfg)
    poses, rgb, dt = stream.frame_poses, stream.rgb, 0.5
    bag = tmp_path / "drive"
    _write_drive_bag(bag, rgb, poses, dt)
    cam_yaml = _write_camera_yaml(tmp_path / "camera.yaml", stream.camera)
    plan_yaml = _write_terrain_plan(tmp_path / "terrains.yaml", stream.scene, poses, dt)
    out = tmp_path / "out"
    args = _parser().parse_args(
        ["pipeline", str(bag), "--small", "--out", str(out), "--camera", str(cam_yaml)]
        + ["--terrains", str(plan_yaml), "--no-figures"]
    )
    assert cmd.run(args) == 0
    data = np.load(out / "features.npz")
    assert data["phi"].shape[:2] == (18, 24)
    assert set(data["channels"][:3]) <= {"grass", "gravel", "road"}
    for m in ("rabrl", "maxent", "cvar", "uncertainty"):
        assert (out / f"costmap_{m}.yaml").is_file() and (out / f"costmap_{m}.pgm").is_file()
    # cells the camera never saw are unknown (255) in the costmap, not the cheapest
    from PIL import Image

    unknown = data["unknown"]
    assert unknown.shape == (18, 24) and 0 < unknown.sum() < unknown.size
    np.testing.assert_array_equal(unknown, ~np.any(data["phi"] != 0, axis=-1))
    for m in ("rabrl", "cvar", "uncertainty"):
        img = np.asarray(Image.open(out / f"costmap_{m}.pgm"))[::-1]
        assert (img[unknown] == 255).all() and (img[~unknown] <= 99).all(), m
    intervals = _rows(out / "intervals.csv")
    assert sum(int(r["frames"]) for r in intervals if r["interval"] == "reward demo 0") >= 2
    assert all(int(r["frames"]) > 0 for r in intervals)
    rows = {r["model"]: r for r in _rows(out / "weights.csv")}
    assert all(np.isfinite(float(v)) for k, v in rows["maxent"].items() if k != "model")
    counts = _rows(out / "label_counts.csv")
    assert [float(r["epsilon"]) for r in counts] == [0.8, 0.4, 0.2]
    assert all(int(r["final"]) <= int(r["initial"]) for r in counts)
    bad = tmp_path / "bad.yaml"
    bad.write_text("terrains: {road: [[2.0, 1.0]]}\n")
    with pytest.raises(ValueError, match="start < end"):
        exp.load_bag_plan(bad)


def test_evidence_rows_name_labels_the_map_disputes():
    """A weak label with evidence that step 8 leaves unmapped reads as disputed, not as
    mapped to the last terrain (its assignment is -1)."""
    from perception.refine import refine_labels
    from rabrl_jax.experiments.pipeline.stages import evidence_rows

    ev = np.array([[6.0, 0.0], [0.0, 5.0], [0.0, 0.2]])
    c = np.zeros((3, 3))
    c[2, 0] = c[0, 2] = 4.0  # L2 (weak on terrain 1) lies with L0 (terrain 0) only
    r = refine_labels(ev, 0.8, min_evidence=1.0, colocation=c, min_colocated=0.3)
    assert r.disputed.tolist() == [False, False, True]
    fates = {row["label"]: row["refined"] for row in evidence_rows(r, ["road", "grass"])}
    assert fates == {
        "L0": "mapped to road",
        "L1": "mapped to grass",
        "L2": "unmapped: disputed by the map",
    }


def test_bag_plan_refuses_misspelt_fields_and_bad_max_range(tmp_path):
    """A misspelt 'reward_demos' silently skipped reward learning (no weights, no costmaps);
    'max_range: far' was a bare 'could not convert string to float'."""
    from rabrl_jax.experiments.pipeline.plan_file import load_bag_plan

    def plan(text):
        path = tmp_path / "terrains.yaml"
        path.write_text("terrains: {road: [[0.0, 4.5]]}\n" + text)
        return load_bag_plan(path)

    assert plan("reward_demos: [[0.0, 4.0]]\n").reward_demos == [(0.0, 4.0)]
    with pytest.raises(ValueError, match="unknown field 'reward_demo' .did you mean 'reward_d"):
        plan("reward_demo: [[0.0, 4.0]]\n")
    with pytest.raises(ValueError, match="map: unknown field 'resoluton' .did you mean 'res"):
        plan("map: {resoluton: 0.5, origin: [0, 0], size: [4, 4]}\n")
    for bad in ("far", "-1", ".nan", ".inf"):
        with pytest.raises(ValueError, match="max_range must be a positive number of metres"):
            plan(f"max_range: {bad}\n")


def test_bag_plan_refuses_overlapping_terrains_and_poses_off_its_map(tmp_path):
    """Overlapping intervals of two terrains labelled their frames twice, silently; poses off
    the YAML's map failed deep in the projection ('pose 0 at (np.float64(5.0), ...)')."""
    from perception.camera import MapGrid
    from rabrl_jax.experiments.pipeline.plan_file import check_poses_on_map, load_bag_plan

    path = tmp_path / "terrains.yaml"
    path.write_text("terrains: {road: [[0.0, 4.5], [9, 10]], grass: [[4.5, 8.0]], mud: [[8, 9]]}\n")
    plan = load_bag_plan(path)  # intervals that touch are fine
    path.write_text("terrains: {road: [[0.0, 4.5]], grass: [[4.0, 8.0]], mud: [[8.5, 9]]}\n")
    with pytest.raises(ValueError, match=r"terrains.road \[0, 4.5\] and terrains.grass \[4, 8\]"):
        load_bag_plan(path)
    path.write_text("terrains: {road: [[0.0, 4.5], [1.0, 2.0]]}\n")  # one terrain: fine
    load_bag_plan(path)
    check_poses_on_map(plan, np.array([[1.0, 1.0, 0.0]]), path)  # no map: nothing to check
    plan = dataclasses.replace(plan, grid=MapGrid(4, 6, 0.5, 10.0, 20.0))
    check_poses_on_map(plan, np.array([[10.1, 20.1, 0.0], [12.9, 21.9, 0.0]]), path)
    with pytest.raises(ValueError, match=r"1 of the 2 frames' poses are off its map \(x 10..13 m"):
        check_poses_on_map(plan, np.array([[10.1, 20.1, 0.0], [13.1, 21.0, 0.0]]), path)


def test_no_progress_option(tmp_path, monkeypatch):
    """'rabrl pipeline' had no --no-progress, which every other long command has (README)."""
    exp = experiments.pipeline
    seen = []

    class Res:
        seconds = 0.0

    def run(out, cfg, seed=0, figures=True, verbose=True):
        seen.append(verbose)
        return Res()

    monkeypatch.setattr(exp, "run", run)
    monkeypatch.setattr(exp, "print_summary", lambda res: None)
    for flag, verbose in (([], True), (["--no-progress"], False)):
        args = _parser().parse_args(["pipeline", "rendered", "--out", str(tmp_path), *flag])
        assert cmd.run(args) == 0
        assert seen[-1] is verbose


def test_seed_is_refused_for_a_bag(tmp_path, capsys):
    """'--seed' was taken and ignored for a bag (run_bag takes none)."""
    from rabrl_jax import cli

    assert cli.main(["pipeline", str(tmp_path), "--seed", "3"]) == 2
    err = capsys.readouterr().err.strip()
    assert (
        err == "rabrl pipeline: error: --seed is for the rendered drive's planning runs, not a bag"
    )
