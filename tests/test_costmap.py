"""Costmaps and their ROS map-server / nav2 files (SPEC 7)."""

import numpy as np
import pytest
import yaml
from PIL import Image

import rabrl_jax as rj
from rabrl_jax.nav.costmap import LETHAL, UNKNOWN, costmap, load_costmap, save_costmap


def small_mdp():
    lab = np.array([[0, 1, 1, 2], [0, 0, 1, 2], [2, 0, 1, 1]])
    pas = np.ones(lab.shape, bool)
    pas[1, 3] = False
    return rj.GridMDP(np.eye(3)[lab], pas, resolution=0.25, origin=(1.0, -2.0))


def test_costmap_values():
    mdp = small_mdp()
    w = np.array([-1.0, 1.0, -2.0])
    cost = costmap(mdp, w, c_min=1.0, reference=1.0)
    assert cost[0, 1] == pytest.approx(1.0)  # asphalt
    assert cost[0, 0] == pytest.approx(3.0)  # grass
    assert cost[0, 3] == pytest.approx(4.0)  # mud
    assert np.isinf(cost[1, 3])
    # default reference: the best passable cell costs c_min
    cost2 = costmap(mdp, w, c_min=0.5)
    assert np.nanmin(np.where(np.isfinite(cost2), cost2, np.nan)) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="shape"):
        costmap(mdp, [1.0, 2.0])
    with pytest.raises(ValueError, match="c_min"):
        costmap(mdp, w, c_min=0.0)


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
    assert img.max(initial=0, where=img < 253) == 252
    cm = load_costmap(ypath)
    assert cm.resolution == 0.25 and cm.origin == (1.0, -2.0)
    assert np.isnan(cm.cost[2, 0]) and np.isinf(cm.cost[1, 3])
    fin = np.isfinite(cost)
    step = (np.nanmax(cost[fin]) - np.nanmin(cost[fin])) / 252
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
    assert cm.cost[0, 0] == 1.0 and np.isinf(cm.cost[0, 1]) and np.isnan(cm.cost[0, 2])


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
