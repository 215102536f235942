"""Costmap files in the ROS map-server / nav2 convention (§7)."""

import re
import warnings

import numpy as np
import pytest
import yaml
from PIL import Image

import rabrl_jax as rj
from rabrl_jax.nav.costmap import costmap, unobserved
from rabrl_jax.nav.costmap_files import LETHAL, UNKNOWN, load_costmap, save_costmap


def small_mdp():
    lab = np.array([[0, 1, 1, 2], [0, 0, 1, 2], [2, 0, 1, 1]])
    pas = np.ones(lab.shape, bool)
    pas[1, 3] = False
    return rj.GridMDP(np.eye(3)[lab], pas, resolution=0.25, origin=(1.0, -2.0))


@pytest.mark.parametrize("fmt", ["pgm", "png"])
def test_round_trip_and_yaml_fields(tmp_path, fmt):
    mdp = small_mdp()
    cost = costmap(mdp, [-1.0, 1.0, -2.0], reference=1.0)
    cost[2, 0] = np.nan  # unknown
    ypath = save_costmap(
        tmp_path / "sub" / "cm",
        cost,
        mdp.passable_np,
        mdp.resolution,
        mdp.origin,
        image_format=fmt,
    )
    meta = yaml.safe_load(ypath.read_text())
    assert meta["image"] == f"cm.{fmt}"
    assert meta["mode"] == "raw"
    assert meta["resolution"] == 0.25
    assert meta["origin"] == [1.0, -2.0, 0.0]
    assert meta["negate"] == 0
    assert 0 < meta["free_thresh"] < meta["occupied_thresh"] < 1
    img = np.asarray(Image.open(tmp_path / "sub" / f"cm.{fmt}"))
    assert img.shape == (3, 4) and img.dtype == np.uint8
    # rows flipped: the image's top row is the grid's last row
    assert img[0, 0] == UNKNOWN  # grid (2, 0)
    assert img[1, 3] == LETHAL  # grid (1, 3)
    assert img[2, 1] == 0  # grid (0, 1): the cheapest cell
    assert img.max(initial=0, where=img < LETHAL) == 99
    assert set(np.unique(img).tolist()) <= set(range(101)) | {255}
    cm = load_costmap(ypath)
    assert cm.resolution == 0.25 and cm.origin == (1.0, -2.0)
    assert cm.unknown.tolist() == np.isnan(cost).tolist()
    assert np.isinf(cm.cost[1, 3]) and not cm.unknown[1, 3]
    fin = np.isfinite(cost)
    assert cm.cost[2, 0] == np.max(cost[fin])  # no cost given: the most expensive traversal
    step = (np.nanmax(cost[fin]) - np.nanmin(cost[fin])) / 99
    assert np.allclose(cm.cost[fin], cost[fin], atol=step / 2 + 1e-12)
    assert not cm.passable[1, 3] and cm.passable[0, 0]


def test_load_trinary_map(tmp_path):
    img = np.array([[254, 0, 205]], np.uint8)  # free, occupied, unknown (top row = grid row 0)
    Image.fromarray(img).save(tmp_path / "m.pgm")
    (tmp_path / "m.yaml").write_text(
        "image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    cm = load_costmap(tmp_path / "m.yaml")
    assert cm.cost[0, 0] == 1.0 and np.isinf(cm.cost[0, 1]) and np.isinf(cm.cost[0, 2])
    assert cm.unknown.tolist() == [[False, False, True]]


def test_load_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        load_costmap(tmp_path / "nope.yaml")
    (tmp_path / "a.yaml").write_text("image: missing.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n")
    with pytest.raises(FileNotFoundError, match="missing.pgm"):
        load_costmap(tmp_path / "a.yaml")
    Image.fromarray(np.zeros((2, 2), np.uint8)).save(tmp_path / "b.pgm")
    (tmp_path / "b.yaml").write_text("image: b.pgm\norigin: [0, 0, 0]\n")
    with pytest.raises(ValueError, match="missing field 'resolution'"):
        load_costmap(tmp_path / "b.yaml")
    (tmp_path / "c.yaml").write_text("image: b.pgm\nresolution: 0.1\norigin: [0,0,0]\nmode: x\n")
    with pytest.raises(ValueError, match="mode"):
        load_costmap(tmp_path / "c.yaml")
    (tmp_path / "d.yaml").write_text("- just a list\n")
    with pytest.raises(ValueError, match="mapping"):
        load_costmap(tmp_path / "d.yaml")


def test_planning_on_loaded_costmap(tmp_path):
    from rabrl_jax.nav.planning import plan

    mdp = small_mdp()
    cost = costmap(mdp, [-1.0, 1.0, -2.0], reference=1.0)
    cm = load_costmap(save_costmap(tmp_path / "cm", cost, mdp.passable_np, 0.25, (0, 0)))
    assert plan(cm, (0, 1), (2, 3)).tolist() == plan(cost, (0, 1), (2, 3)).tolist()


# --- how nav2 reads the files (§7) -------------------------------------------------------
#
# Both rules are written out from the nav2 sources (documentation of record):
# nav2_map_server/src/map_io.cpp, loadMapFromFile, MapMode::Raw: the pixel's grey value
# v = round(shade * 255) becomes the OccupancyGrid value v if 0 <= v <= 100, else -1 (unknown);
# negate is ignored in raw mode.
# nav2_costmap_2d/plugins/static_layer.cpp, StaticLayer::interpretValue, applied to the
# OccupancyGrid value as an unsigned char (-1 -> 255): with track_unknown_space and
# unknown_cost_value = -1 (255) -> NO_INFORMATION (255); value >= lethal_cost_threshold (100)
# -> LETHAL_OBSTACLE (254); trinary_costmap -> FREE_SPACE (0); else
# (unsigned char)(value / lethal_cost_threshold * 254).
# ROS 1 map_server (image_loader.cpp, RAW): the pixel value is stored as the int8 cell value,
# so 255 -> -1 (unknown) and 0..100 are kept, the same as nav2 for our values.

NO_INFORMATION, LETHAL_OBSTACLE = 255, 254


def nav2_map_server_raw(pixels: np.ndarray) -> np.ndarray:
    """OccupancyGrid values (int) of a raw-mode image: 0..100 kept, the rest -1."""
    v = pixels.astype(np.int64)
    return np.where((v >= 0) & (v <= 100), v, -1)


def ros1_map_server_raw(pixels: np.ndarray) -> np.ndarray:
    """ROS 1: the pixel value cast to int8."""
    return pixels.astype(np.uint8).view(np.int8).astype(np.int64)


def nav2_static_layer(occ: np.ndarray, lethal_cost_threshold=100, trinary=False) -> np.ndarray:
    """costmap_2d costs of OccupancyGrid values with track_unknown_space: true."""
    value = (occ.astype(np.int64) % 256).astype(np.int64)  # int8 -> unsigned char
    scaled = np.floor(value / lethal_cost_threshold * LETHAL_OBSTACLE).astype(np.int64)
    out = np.where(value >= lethal_cost_threshold, LETHAL_OBSTACLE, 0 if trinary else scaled)
    return np.where(value == 255, NO_INFORMATION, out)


@pytest.fixture(scope="module")
def village_small_costmap(tmp_path_factory):
    scen = rj.load_scenario("village-small")
    mdp = scen.mdp
    w = np.array([-1.0, 0.0, -2.0])[: mdp.num_features]
    unk = np.zeros(mdp.shape, bool)
    unk[0, :5] = mdp.passable_np[0, :5]  # a few unobserved cells
    cost = costmap(mdp, w, reference=1.0, unknown=unk, unknown_reward=-2.0)
    ypath = save_costmap(
        tmp_path_factory.mktemp("v") / "cm",
        cost,
        mdp.passable_np,
        mdp.resolution,
        mdp.origin,
        unknown=unk,
    )
    return mdp, cost, unk, ypath


@pytest.mark.parametrize("server", [nav2_map_server_raw, ros1_map_server_raw])
def test_nav2_reads_the_file_as_meant(village_small_costmap, server):
    mdp, cost, unk, ypath = village_small_costmap
    img = np.asarray(Image.open(ypath.with_suffix(".pgm")))[::-1]  # grid orientation
    nav = nav2_static_layer(server(img))
    obstacles = ~mdp.passable_np
    assert obstacles.sum() > 0 and unk.sum() > 0
    assert np.all(nav[obstacles] == LETHAL_OBSTACLE)
    assert np.all(nav[unk] == NO_INFORMATION)
    trav = mdp.passable_np & ~unk
    assert np.all(nav[trav] < 253)  # every passable, observed cell is a traversal cost
    # the order of traversal costs is preserved (ties only within one quantisation step)
    c, n = cost[trav], nav[trav]
    order = np.argsort(c, kind="stable")
    assert np.all(np.diff(n[order]) >= 0)
    assert len(np.unique(n)) == len(np.unique(c))
    # and the round trip through load_costmap gives the same costs and masks
    cm = load_costmap(ypath)
    step = (c.max() - c.min()) / 99
    np.testing.assert_allclose(cm.cost[trav], c, atol=step / 2 + 1e-12)
    assert np.all(np.isinf(cm.cost[obstacles]))
    assert cm.unknown.tolist() == unk.tolist()
    np.testing.assert_allclose(cm.cost[unk], cost[unk])
    assert cm.cost[unk][0] == pytest.approx(1.0 - (-2.0) + 1.0)


def test_unobserved_cells_are_unknown_and_risk_averse(tmp_path):
    from rabrl_jax.nav.planning import plan

    lab = np.zeros((3, 5), int)  # grass everywhere ...
    feats = np.eye(3)[lab]
    feats[1, 1:4] = 0.0  # ... except a strip that perception never saw
    mdp = rj.GridMDP(feats)
    unk = unobserved(mdp)
    assert unk.tolist() == (np.abs(feats).sum(-1) == 0).tolist()
    w = np.array([-1.0, 1.0, -2.0])
    plain = costmap(mdp, w, reference=1.0)
    assert plain[1, 2] < plain[0, 2]  # the bug: unseen cells look the cheapest
    cost = costmap(mdp, w, reference=1.0, unknown=unk)
    assert cost[1, 2] == pytest.approx(1.0 - w.min() + 1.0)  # the cost of reward min(w)
    assert cost[1, 2] > cost[0, 2]
    cost_w = costmap(mdp, w, reference=1.0, unknown=unk, unknown_reward=-3.0)
    assert cost_w[1, 2] == pytest.approx(5.0)
    # the planner goes around the unknown strip when that is cheaper, and through it otherwise
    assert not unk[tuple(plan(cost, (1, 0), (1, 4)).T)].any()
    walled = cost.copy()
    walled[0, :] = walled[2, :] = np.inf
    walled[:, 0] = walled[:, 4] = 1.0
    p = plan(walled, (1, 0), (1, 4))
    assert unk[tuple(p.T)].sum() == 3
    # files: 255, and load_costmap gives the cells back as unknown, at the same cost
    cm = load_costmap(save_costmap(tmp_path / "u", cost, mdp.passable_np, unknown=unk))
    img = np.asarray(Image.open(tmp_path / "u.pgm"))[::-1]
    assert np.all(img[unk] == UNKNOWN) and np.all(img[~unk] <= 99)
    assert cm.unknown.tolist() == unk.tolist()
    np.testing.assert_allclose(cm.cost[unk], cost[unk])
    assert plan(cm, (1, 0), (1, 4)).tolist() == plan(cost, (1, 0), (1, 4)).tolist()
    with pytest.raises(ValueError, match="unknown must be an"):
        costmap(mdp, w, unknown=np.zeros((2, 2), bool))
    with pytest.raises(ValueError, match="bool"):
        costmap(mdp, w, unknown=np.zeros((3, 5)))


def _write_map(tmp_path, yaml_text, pixels=None, name="m"):
    if pixels is not None:
        Image.fromarray(pixels).save(tmp_path / f"{name}.png")
    (tmp_path / f"{name}.yaml").write_text(f"image: {name}.png\n" + yaml_text)
    return tmp_path / f"{name}.yaml"


def test_origin_yaw_negate_and_colour(tmp_path):
    grey = np.array([[0, 50, 100]], np.uint8)
    base = "mode: raw\nresolution: 0.1\n"
    y = _write_map(tmp_path, base + "origin: [0, 0, 0.5]\n", grey)
    with pytest.raises(ValueError, match=r"m.yaml: origin yaw 0.5 is not supported"):
        load_costmap(y)
    y = _write_map(tmp_path, base + "origin: [1, 2, 0]\nnegate: 'yes'\n", grey)
    with pytest.warns(UserWarning, match=r"m.yaml: 'negate' is ignored in raw mode"):
        negated = load_costmap(y)
    assert negated.origin == (1.0, 2.0)
    y = _write_map(tmp_path, base + "origin: [0, 0]\nnegate: yes\n", grey)
    with pytest.warns(UserWarning, match="ignored in raw mode"):
        assert load_costmap(y).cost.shape == (1, 3)
    # read as nav2 reads it: the same costs as without negate
    y = _write_map(tmp_path, base + "origin: [1, 2, 0]\n", grey, name="plain")
    np.testing.assert_array_equal(negated.cost, load_costmap(y).cost)
    y = _write_map(tmp_path, base + "origin: [0, 0, 0]\nnegate: maybe\n", grey)
    with pytest.raises(ValueError, match=r"m.yaml: field 'negate' must be 0, 1, true or false"):
        load_costmap(y)
    # trinary maps honour a string negate too
    tri = "resolution: 0.1\norigin: [0, 0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    y = _write_map(tmp_path, tri + "negate: 'yes'\n", np.array([[254, 0]], np.uint8))
    assert np.isinf(load_costmap(y).cost[0, 0]) and load_costmap(y).cost[0, 1] == 1.0
    rgb = np.zeros((1, 3, 3), np.uint8)
    rgb[0, 0] = (200, 10, 10)
    y = _write_map(tmp_path, base + "origin: [0, 0, 0]\n", rgb)
    with pytest.raises(ValueError, match="colour image"):
        load_costmap(y)
    y = _write_map(tmp_path, base + "origin: [0, 0, 0]\n", np.repeat(grey[..., None], 3, -1))
    np.testing.assert_array_equal(load_costmap(y).cost, load_costmap(y).cost)
    assert np.isinf(load_costmap(y).cost[0, 2])


def test_old_costmap_files_are_read_with_a_warning(tmp_path):
    y = _write_map(
        tmp_path,
        "mode: raw\nresolution: 0.1\norigin: [0, 0, 0]\ncost_min: 1.0\ncost_max: 4.0\n",
        np.array([[0, 252, 254, 255]], np.uint8),
    )
    with pytest.warns(UserWarning, match="old costmap encoding"):
        cm = load_costmap(y)
    assert cm.cost[0, :2].tolist() == [1.0, 4.0] and np.isinf(cm.cost[0, 2])
    assert cm.unknown.tolist() == [[False, False, False, True]] and cm.cost[0, 3] == 4.0


def test_trinary_map_in_raw_mode_is_refused_and_mode_is_recorded(tmp_path):
    """A map_server trinary map (0 occupied, 205 unknown, 254 free) with 'mode: raw' would
    read its obstacles as the cheapest cells: refused; with 'mode: trinary' it reads right."""
    pix = np.array([[254, 0, 205], [254, 254, 0]], np.uint8)
    rest = "resolution: 1.0\norigin: [0, 0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    with pytest.raises(ValueError, match="set 'mode: trinary'"):
        load_costmap(_write_map(tmp_path, "mode: raw\n" + rest, pix))
    cm = load_costmap(_write_map(tmp_path, "mode: trinary\n" + rest, pix, name="t"))
    assert cm.mode == "trinary"
    assert np.isinf(cm.cost[1, 1]) and cm.cost[1, 0] == 1.0  # image row 0 is the top
    # a raw file of this project's own encoding is read raw
    ypath = save_costmap(tmp_path / "own", np.array([[1.0, 2.0], [np.inf, 3.0]]))
    assert load_costmap(ypath).mode == "raw"


@pytest.mark.parametrize("mode", ["trinary", "scale"])
def test_own_raw_costmap_read_with_thresholds_warns(tmp_path, mode):
    """The reverse mistake: a costmap written for 'mode: raw' whose YAML was edited to a
    threshold mode is read as nav2 reads it (its cheapest pixel, 0, is occupied), with a
    warning naming the raw-mode fields; an ordinary trinary map gives no warning."""
    ypath = save_costmap(tmp_path / "own", np.array([[1.0, 2.0], [np.inf, 3.0]]))
    text = ypath.read_text().replace("mode: raw", f"mode: {mode}")
    ypath.write_text(text)
    with pytest.warns(UserWarning, match="raw-mode cost fields cost_min, cost_max"):
        cm = load_costmap(ypath)
    assert cm.mode == mode and np.isinf(cm.cost[0, 0])  # the cost-1 cell (pixel 0) is occupied
    rest = "resolution: 1.0\norigin: [0, 0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    pix = np.array([[254, 0, 205]], np.uint8)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_costmap(_write_map(tmp_path, f"mode: {mode}\n" + rest, pix, name="t"))


def test_save_refuses_non_positive_costs(tmp_path):
    for bad in (-1.0, 0.0, -np.inf):
        with pytest.raises(ValueError, match="cost must"):
            save_costmap(tmp_path / "c", np.array([[1.0, bad], [2.0, 3.0]]))
    assert not (tmp_path / "c.yaml").exists()


TRI = "resolution: 1.0\norigin: [0, 0, 0]\nnegate: 0\n"


def test_thresholds_are_checked_and_mode_is_read_in_any_case(tmp_path):
    """Swapped thresholds (free_thresh > occupied_thresh) read occupied cells as free here
    and differently in nav2: refused, naming both; so are non-numbers and values outside
    [0, 1]. 'mode: Trinary' is trinary, as nav2 lowercases it."""
    pix = np.array([[254, 0, 205]], np.uint8)
    bad = [
        ("occupied_thresh: 0.1\nfree_thresh: 0.9\n", "free_thresh 0.9 must be below occupied"),
        ("occupied_thresh: 0.5\nfree_thresh: 0.5\n", "free_thresh 0.5 must be below"),
        ("occupied_thresh: high\nfree_thresh: 0.2\n", "field 'occupied_thresh' must be a number"),
        ("occupied_thresh: 65\nfree_thresh: 0.2\n", "field 'occupied_thresh' must be in [0, 1]"),
        ("occupied_thresh: 0.65\nfree_thresh: -0.1\n", "field 'free_thresh' must be in [0, 1]"),
    ]
    for i, (thresholds, words) in enumerate(bad):
        y = _write_map(tmp_path, TRI + thresholds, pix, name=f"b{i}")
        with pytest.raises(ValueError, match=re.escape(f"b{i}.yaml: {words}")):
            load_costmap(y)
    good = TRI + "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
    for mode in ("Trinary", "TRINARY"):
        cm = load_costmap(_write_map(tmp_path, f"mode: {mode}\n" + good, pix, name="g"))
        assert cm.mode == "trinary" and cm.unknown.tolist() == [[False, False, True]]
    ypath = save_costmap(tmp_path / "own", np.array([[1.0, 2.0], [np.inf, 3.0]]))
    raw = load_costmap(ypath)
    ypath.write_text(ypath.read_text().replace("mode: raw", "mode: Raw"))
    np.testing.assert_array_equal(load_costmap(ypath).cost, raw.cost)


def test_misspelt_field_is_refused_but_other_keys_pass(tmp_path):
    """'mdoe: raw' would leave the file in the default trinary mode (map_server ignores the
    key), reading its costs with thresholds: refused with the field it resembles. Keys close
    to no missing field (another tool's) are ignored, as map_server ignores them."""
    ypath = save_costmap(tmp_path / "own", np.array([[1.0, 2.0], [np.inf, 3.0]]))
    text = ypath.read_text()
    for typo, field in (("mdoe: raw", "mode"), ("mod: raw", "mode")):
        ypath.write_text(text.replace("mode: raw", typo))
        with pytest.raises(
            ValueError, match=f"unknown field '{typo[:-5]}': did you mean '{field}'"
        ):
            load_costmap(ypath)
    ypath.write_text(text.replace("free_thresh:", "free_threshold:"))
    with pytest.raises(ValueError, match="did you mean 'free_thresh'"):
        load_costmap(ypath)
    ypath.write_text(text + "elevation_image: e.pgm\nmin_height: -1.0\nbinary: false\n")
    assert load_costmap(ypath).mode == "raw"
    # another YAML (a scenario's, weights.yaml) is not a map: named so, not as a typo of 'mode'
    (tmp_path / "w.yaml").write_text("scenario: yard\nmethod: discrete\nweights: [1, 2]\n")
    with pytest.raises(ValueError, match=r"w.yaml: no field 'image': not a map_server map YAML"):
        load_costmap(tmp_path / "w.yaml")
    ypath.write_text(text.replace("image:", "imgae:"))
    with pytest.raises(ValueError, match="unknown field 'imgae': did you mean 'image'"):
        load_costmap(ypath)


def test_yaml_that_is_a_folder_or_an_image_is_named(tmp_path):
    (tmp_path / "d.yaml").mkdir()
    with pytest.raises(FileNotFoundError, match="not found"):
        load_costmap(tmp_path / "d.yaml")
    ypath = save_costmap(tmp_path / "own", np.array([[1.0, 2.0], [np.inf, 3.0]]))
    from rabrl_jax.nav.costmap_files import read_yaml_mapping

    with pytest.raises(ValueError, match="d.yaml: a folder, not a YAML file"):
        read_yaml_mapping(tmp_path / "d.yaml", "a mapping")
    image = ypath.with_suffix(".pgm")
    with pytest.raises(ValueError, match=r"own.pgm: not a text \(YAML\) file"):
        read_yaml_mapping(image, "a mapping")


def test_alpha_channel_as_nav2_reads_it(tmp_path):
    """nav2's map_server ignores alpha in raw mode, makes a non-opaque pixel unknown in scale
    mode, and averages the opacity into the shade in trinary mode (an opaque 205, unknown in a
    PGM, becomes free): raw and scale are read so, a trinary file where alpha changes a cell's
    class is refused, one where it changes none is read."""
    grey = np.array([[254, 0, 205, 254]], np.uint8)
    alpha = np.array([[255, 255, 255, 0]], np.uint8)
    la = np.stack([grey, alpha], -1)
    th = "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
    scale = load_costmap(_write_map(tmp_path, "mode: scale\n" + TRI + th, la, name="s"))
    assert scale.unknown.tolist() == [[False, False, True, True]]  # transparent 254: unknown
    assert scale.cost[0, 0] == 1.0 and np.isinf(scale.cost[0, 1])
    with pytest.raises(ValueError, match=r"t.png: the image has an alpha channel.*unknown witho"):
        load_costmap(_write_map(tmp_path, "mode: trinary\n" + TRI + th, la, name="t"))
    opaque = np.stack([grey[:, :2], alpha[:, :2]], -1)  # 254 and 0, opaque: same classes
    cm = load_costmap(_write_map(tmp_path, "mode: trinary\n" + TRI + th, opaque, name="o"))
    assert cm.cost[0, 0] == 1.0 and np.isinf(cm.cost[0, 1]) and not cm.unknown.any()
    cost = np.array([[1.0, 2.0], [np.inf, 3.0]])
    ypath = save_costmap(tmp_path / "own", cost, image_format="png")
    img = np.asarray(Image.open(tmp_path / "own.png"))
    rgba = np.dstack([img, img, img, np.where(img == 100, 0, 255).astype(np.uint8)])
    Image.fromarray(rgba, "RGBA").save(tmp_path / "own.png")
    np.testing.assert_array_equal(load_costmap(ypath).cost, load_costmap(ypath).cost)
    assert np.isinf(load_costmap(ypath).cost[1, 0]) and load_costmap(ypath).cost[0, 0] == 1.0


def test_save_refuses_bad_origins_and_a_file_for_a_folder(tmp_path):
    """A NaN origin was written into the YAML (which load_costmap and nav2 then refuse), a
    yaw was 'too many values to unpack', and a file in the way a bare FileExistsError."""
    cost = np.array([[1.0, 2.0], [3.0, 4.0]])
    for origin, words in [
        ((np.nan, 0.0), "two finite numbers"),
        ((0.0,), "two finite numbers"),
        ((0.0, 0.0, 0.5), "origin yaw 0.5 is not supported"),
        (None, r"origin must be \(x, y\)"),
    ]:
        with pytest.raises(ValueError, match=words):
            save_costmap(tmp_path / "c", cost, origin=origin)
    assert not (tmp_path / "c.yaml").exists()
    assert load_costmap(save_costmap(tmp_path / "c", cost, origin=(1, 2, 0))).origin == (1.0, 2.0)
    (tmp_path / "f").write_text("x")
    with pytest.raises(ValueError, match="f exists and is not a folder"):
        save_costmap(tmp_path / "f" / "sub" / "c", cost)


def test_sixteen_bit_images_read_by_their_shade(tmp_path):
    """A 16-bit map image read as Pillow converts it, clipped at 255: every cell above 255
    (v = 5000 of 65535, a free cell) became 255; nav2 reads its shade v / 65535."""
    th = "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
    pix16 = np.array([[65535, 0, 52685]], np.uint16)  # free, occupied, unknown (205 * 257)
    Image.fromarray(pix16).save(tmp_path / "m16.png")
    assert Image.open(tmp_path / "m16.png").mode.startswith("I")
    (tmp_path / "m16.yaml").write_text("image: m16.png\nmode: trinary\n" + TRI + th)
    cm = load_costmap(tmp_path / "m16.yaml")
    assert cm.cost[0, 0] == 1.0 and np.isinf(cm.cost[0, 1])
    assert cm.unknown.tolist() == [[False, False, True]]
    raw16 = np.array([[0, 99 * 257, 100 * 257, 255 * 257]], np.uint16)  # raw 0, 99, 100, 255
    Image.fromarray(raw16).save(tmp_path / "r16.png")
    (tmp_path / "r16.yaml").write_text(
        "image: r16.png\nmode: raw\n" + TRI + th + "cost_min: 1.0\ncost_max: 2.0\n"
        "traversal_max: 99\nunknown_cost: 2.0\n"
    )
    cm = load_costmap(tmp_path / "r16.yaml")
    assert cm.cost[0, :2].tolist() == [1.0, 2.0] and np.isinf(cm.cost[0, 2])
    assert cm.unknown.tolist() == [[False, False, False, True]]


def test_save_refuses_a_passable_mask_that_is_not_boolean(tmp_path):
    # passable=np.full(shape, 0.5) (a probability map in the mask's place) was read as all
    # passable, silently; GridMDP refuses the same mask
    cost = np.ones((2, 3))
    for bad in (np.full((2, 3), 0.5), np.full((2, 3), 2)):
        with pytest.raises(ValueError, match=r"passable must be boolean \(or 0/1\)"):
            save_costmap(tmp_path / "c", cost, bad)
    assert not (tmp_path / "c.yaml").exists()
    mask = np.array([[1, 0, 1], [1, 1, 1]])
    read = load_costmap(save_costmap(tmp_path / "ok", cost, mask))
    np.testing.assert_array_equal(read.passable, mask.astype(bool))


def test_an_error_while_writing_leaves_the_previous_costmap_as_it_was(tmp_path, monkeypatch):
    # the image was written in place, then the YAML: an error (or Ctrl-C) between them left
    # the new image beside the old YAML, and one during the image a truncated file
    import rabrl_jax.nav.costmap_files as cf

    old = save_costmap(tmp_path / "c", np.ones((2, 3)))
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}

    def broken(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cf.yaml, "safe_dump", broken)
    with pytest.raises(KeyboardInterrupt):
        save_costmap(tmp_path / "c", np.full((2, 3), 3.0), np.array([[1, 0, 1], [1, 1, 1]]))
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before  # no .tmp left
    monkeypatch.undo()
    assert load_costmap(old).passable.all()
