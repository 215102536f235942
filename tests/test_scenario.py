"""Scenario files: round trip, the alternative encodings, and loading errors."""

import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

import rabrl_jax as rj
from rabrl_jax.scenarios import Scenario, TestCase, load_scenario, save_scenario

TERRAINS = ("grass", "asphalt", "mud")


def make_scenario():
    lab = np.zeros((6, 8), int)
    lab[2, :] = 1
    lab[4:, 5:] = 2
    pas = np.ones((6, 8), bool)
    pas[0, 0] = False
    mdp = rj.GridMDP(np.eye(3)[lab], pas, resolution=0.5, origin=(10.0, 20.0))
    demos = (rj.Demonstration([(2, c) for c in range(0, 7)]),)
    tests = (TestCase("T1", (1, 1), (5, 7)),)
    return Scenario("yard", TERRAINS, mdp, demos, tests, "mud")


def write(tmp_path, **overrides):
    scen = make_scenario()
    path = save_scenario(scen, tmp_path)
    meta = yaml.safe_load(path.read_text())
    for k, v in overrides.items():
        if v is None:
            meta.pop(k, None)
        else:
            meta[k] = v
    path.write_text(yaml.safe_dump(meta))
    return path


def test_round_trip(tmp_path):
    scen = make_scenario()
    path = save_scenario(scen, tmp_path / "s")
    assert path.name == "scenario.yaml"
    for arg in (path, tmp_path / "s", str(tmp_path / "s")):
        got = load_scenario(arg)
        assert got.name == "yard" and got.terrains == TERRAINS and got.dangerous == "mud"
        assert got.dangerous_index == 2
        np.testing.assert_array_equal(got.mdp.features_np, scen.mdp.features_np)
        np.testing.assert_array_equal(got.mdp.passable_np, scen.mdp.passable_np)
        assert got.mdp.resolution == 0.5 and got.mdp.origin == (10.0, 20.0)
        assert got.demos == scen.demos and got.tests == scen.tests


def test_png_features_and_xy_demo(tmp_path):
    scen = make_scenario()
    for i, t in enumerate(TERRAINS):
        img = (scen.mdp.features_np[..., i] * 255).astype(np.uint8)[::-1]  # map convention
        Image.fromarray(img).save(tmp_path / f"{t}.png")
    Image.fromarray((scen.mdp.passable_np * 255).astype(np.uint8)[::-1]).save(tmp_path / "p.png")
    # poses in metres along row 2 (y = 20 + 2.25), x from 10.25 to 13.25
    xs = 10.25 + 0.5 * np.arange(7)
    rows = "\n".join(f"{x},{21.25},0.0" for x in xs)
    (tmp_path / "drive.csv").write_text("x,y,yaw\n" + rows + "\n")
    meta = {
        "resolution": 0.5,
        "origin": [10.0, 20.0],
        "terrains": list(TERRAINS),
        "features": {t: f"{t}.png" for t in TERRAINS},
        "passable": "p.png",
        "demonstrations": ["drive.csv"],
    }
    (tmp_path / "scenario.yaml").write_text(yaml.safe_dump(meta))
    got = load_scenario(tmp_path)
    np.testing.assert_allclose(got.mdp.features_np, scen.mdp.features_np)
    np.testing.assert_array_equal(got.mdp.passable_np, scen.mdp.passable_np)
    assert got.demos == scen.demos
    assert got.tests == () and got.dangerous is None and got.name == tmp_path.name


def test_missing_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="scenario not found"):
        load_scenario(tmp_path / "nothing")
    path = write(tmp_path)
    (tmp_path / "demo_0.csv").unlink()
    with pytest.raises(FileNotFoundError, match=r"demonstrations\[0\].*demo_0.csv"):
        load_scenario(path)
    path = write(tmp_path, features="nope.npz")
    with pytest.raises(FileNotFoundError, match="features: file not found"):
        load_scenario(path)
    (tmp_path / "drives").mkdir()
    path = write(tmp_path, demonstrations=["drives"])
    with pytest.raises(ValueError, match=r"demonstrations\[0\]: .*drives is a folder, not a file"):
        load_scenario(path)


def test_missing_and_bad_fields(tmp_path):
    with pytest.raises(ValueError, match="missing required field 'terrains'"):
        load_scenario(write(tmp_path, terrains=None))
    with pytest.raises(ValueError, match="'resolution' must be positive"):
        load_scenario(write(tmp_path, resolution=-1))
    with pytest.raises(ValueError, match="connectivity"):
        load_scenario(write(tmp_path, connectivity=6))
    with pytest.raises(ValueError, match="'dangerous': 'lava'"):
        load_scenario(write(tmp_path, dangerous="lava"))
    (tmp_path / "scenario.yaml").write_text("name: [unclosed\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        load_scenario(tmp_path)


def test_unknown_terrain_and_shape_mismatch(tmp_path):
    scen = make_scenario()
    path = write(tmp_path)
    arrays = {t: scen.mdp.features_np[..., i] for i, t in enumerate(TERRAINS)}
    np.savez(tmp_path / "features.npz", water=arrays["mud"], **arrays)
    with pytest.raises(ValueError, match="'water' is not a terrain"):
        load_scenario(path)
    arrays["mud"] = np.zeros((5, 8))
    np.savez(tmp_path / "features.npz", **arrays)
    with pytest.raises(
        ValueError, match=r"terrain 'mud'.*shape \[5, 8\] does not match .*\[6, 8\]"
    ):
        load_scenario(path)
    del arrays["mud"]
    np.savez(tmp_path / "features.npz", **arrays)
    with pytest.raises(ValueError, match="no array for terrain 'mud'"):
        load_scenario(path)
    with pytest.raises(ValueError, match="features: 'lava' is not a terrain"):
        load_scenario(write(tmp_path, features={"lava": "x.png"}))
    with pytest.raises(ValueError, match="features: no file for terrain 'mud'"):
        load_scenario(write(tmp_path, features={"grass": "g.png", "asphalt": "a.png"}))


def test_pickled_npz_is_refused(tmp_path):
    path = write(tmp_path)
    np.savez(tmp_path / "features.npz", grass=np.array([object()], dtype=object))
    with pytest.raises(ValueError, match="pickle"):
        load_scenario(path)


def test_bad_demonstrations(tmp_path):
    path = write(tmp_path)
    (tmp_path / "demo_0.csv").write_text("row,col\n2,6\n2,7\n2,8\n")
    with pytest.raises(ValueError, match="demo_0.csv.*off the 6x8 map"):
        load_scenario(path)
    (tmp_path / "demo_0.csv").write_text("row,col\n1,1\n0,0\n")
    with pytest.raises(ValueError, match="demo_0.csv.*impassable"):
        load_scenario(path)
    (tmp_path / "demo_0.csv").write_text("row,col\n1,1\n3,3\n")
    with pytest.raises(ValueError, match="demo_0.csv.*not a move"):
        load_scenario(path)
    (tmp_path / "demo_0.csv").write_text("a,b\n1,1\n1,2\n")
    with pytest.raises(ValueError, match="row,col or x,y"):
        load_scenario(path)
    (tmp_path / "demo_0.csv").write_text("x,y\n0,0\n1,1\n")
    with pytest.raises(ValueError, match="demo_0.csv.*off the 6x8 map"):
        load_scenario(path)
    (tmp_path / "demo_0.csv").write_text("row,col\n1,one\n")
    with pytest.raises(ValueError, match="non-numeric"):
        load_scenario(path)


def test_unknown_and_misspelt_fields_are_refused(tmp_path):
    path = write(tmp_path, dangerous=None)
    meta = yaml.safe_load(path.read_text())
    meta["dangerus"] = "mud"
    path.write_text(yaml.safe_dump(meta))
    with pytest.raises(ValueError, match=r"unknown field 'dangerus' \(did you mean 'dangerous'\?"):
        load_scenario(path)
    meta.pop("dangerus")
    meta["tets"] = meta.pop("tests")
    path.write_text(yaml.safe_dump(meta))
    with pytest.raises(ValueError, match=r"unknown field 'tets' \(did you mean 'tests'\?"):
        load_scenario(path)
    with pytest.raises(ValueError, match=r"tests\[0\]: unknown field 'gaol' \(did you mean 'goal'"):
        load_scenario(write(tmp_path, tests=[{"start": [1, 1], "gaol": [2, 2]}]))
    with pytest.raises(ValueError, match=r"passable: unknown field 'kye'"):
        load_scenario(write(tmp_path, passable={"file": "features.npz", "kye": "passable"}))
    with pytest.raises(ValueError, match=r"unknown field 'colour' \(the fields are name, "):
        load_scenario(write(tmp_path, colour="red"))


def test_truncated_and_non_npz_files(tmp_path):
    path = write(tmp_path)
    data = (tmp_path / "features.npz").read_bytes()
    (tmp_path / "features.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(
        ValueError, match=r"features.npz: not a valid NPZ file, truncated or corrupt"
    ):
        load_scenario(path)
    (tmp_path / "features.npz").write_bytes(b"hello, this is text\n")
    with pytest.raises(ValueError, match=r"features.npz: not an NPZ \(zip\) archive"):
        load_scenario(path)
    np.save(tmp_path / "single.npy", np.zeros((6, 8)))
    (tmp_path / "features.npz").write_bytes((tmp_path / "single.npy").read_bytes())
    with pytest.raises(ValueError, match=r"a single .npy array, not an NPZ archive"):
        load_scenario(path)
    (tmp_path / "features.npz").write_bytes(b"")
    with pytest.raises(ValueError, match=r"features.npz: empty"):
        load_scenario(path)


def test_complex_arrays_are_refused(tmp_path):
    scen = make_scenario()
    path = write(tmp_path)
    arrays = {t: scen.mdp.features_np[..., i] for i, t in enumerate(TERRAINS)}
    arrays["mud"] = arrays["mud"] + 1j * 0.5
    np.savez(tmp_path / "features.npz", **arrays)
    with pytest.raises(ValueError, match=r"terrain 'mud': complex values"):
        load_scenario(path)


def _png_scenario(tmp_path, grass_image):
    scen = make_scenario()
    for i, t in enumerate(TERRAINS):
        img = (scen.mdp.features_np[..., i] * 255).astype(np.uint8)[::-1]
        Image.fromarray(img).save(tmp_path / f"{t}.png")
    Image.fromarray(grass_image).save(tmp_path / "grass.png")
    (tmp_path / "d.csv").write_text("row,col\n2,0\n2,1\n")
    meta = {
        "resolution": 0.5,
        "terrains": list(TERRAINS),
        "features": {t: f"{t}.png" for t in TERRAINS},
        "demonstrations": ["d.csv"],
    }
    (tmp_path / "scenario.yaml").write_text(yaml.safe_dump(meta))
    return scen


def test_colour_png_is_refused_grey_rgb_is_read(tmp_path):
    grass = (make_scenario().mdp.features_np[..., 0] * 255).astype(np.uint8)[::-1]
    rgb = np.repeat(grass[..., None], 3, axis=-1)
    scen = _png_scenario(tmp_path, rgb)  # grey stored as RGB: the same values
    got = load_scenario(tmp_path)
    np.testing.assert_allclose(got.mdp.features_np, scen.mdp.features_np)
    rgb[0, 0] = (255, 0, 0)
    _png_scenario(tmp_path, rgb)
    with pytest.raises(ValueError, match=r"grass.png: a colour image \(mode RGB, 1 pixel with"):
        load_scenario(tmp_path)
    rgba = np.concatenate([np.repeat(grass[..., None], 3, -1), np.full(grass.shape + (1,), 9)], -1)
    _png_scenario(tmp_path, rgba.astype(np.uint8))
    with pytest.raises(ValueError, match=r"grass.png: the image \(mode RGBA\) has transparent"):
        load_scenario(tmp_path)


def test_utf8_bom_csv_from_excel_is_read(tmp_path):
    scen = make_scenario()
    path = write(tmp_path)
    rows = "\r\n".join(f"{r},{c}" for r, c in scen.demos[0].cells.tolist())
    (tmp_path / "demo_0.csv").write_bytes(("\ufeffrow,col\r\n" + rows + "\r\n").encode("utf-8"))
    assert load_scenario(path).demos == scen.demos
    (tmp_path / "demo_0.csv").write_bytes(b"row,col\n2,\xff\n")
    with pytest.raises(ValueError, match="demo_0.csv: not UTF-8 text"):
        load_scenario(path)


def test_messages_print_plain_numbers(tmp_path):
    path = write(tmp_path)
    (tmp_path / "demo_0.csv").write_text("row,col\n1,1\n0,0\n")
    with pytest.raises(ValueError) as e:
        load_scenario(path)
    assert "(0, 0)" in str(e.value) and "np." not in str(e.value)
    (tmp_path / "demo_0.csv").write_text("row,col\n1,1\n3,3\n")
    with pytest.raises(ValueError) as e:
        load_scenario(path)
    assert "from (1, 1) to (3, 3)" in str(e.value) and "np." not in str(e.value)
    with pytest.raises(ValueError) as e:
        rj.Demonstration(np.array([[1, 1], [2, 2], [1, 1]]))
    assert "the goal (1, 1) is visited" in str(e.value)
    (tmp_path / "demo_0.csv").write_text("x,y\n0,0\n1,1\n")
    with pytest.raises(ValueError) as e:
        load_scenario(path)
    assert "origin (10, 20)" in str(e.value) and "np." not in str(e.value)


def test_bad_tests(tmp_path):
    with pytest.raises(ValueError, match=r"tests\[0\] \(T1\) start \(0, 0\) is on an obstacle"):
        load_scenario(write(tmp_path, tests=[{"name": "T1", "start": [0, 0], "goal": [1, 1]}]))
    with pytest.raises(ValueError, match=r"tests\[0\].*goal \(9, 9\) is off"):
        load_scenario(write(tmp_path, tests=[{"start": [1, 1], "goal": [9, 9]}]))
    with pytest.raises(ValueError, match="missing required field 'goal'"):
        load_scenario(write(tmp_path, tests=[{"start": [1, 1]}]))


def test_builtin_village_small():
    scen = load_scenario("village-small")
    assert scen.terrains == TERRAINS and scen.dangerous == "mud"
    assert len(scen.tests) == 3 and 3 <= len(scen.demos) <= 5


def test_pose_track_on_an_obstacle_names_the_pose(tmp_path):
    """QA 9 (examples/README.md): a pose of a track on an obstacle is an error naming the file,
    the pose and its position in metres."""
    import shutil

    d = tmp_path / "yard"
    shutil.copytree(Path(__file__).resolve().parents[1] / "examples" / "yard", d)
    rows = (d / "drive_west.csv").read_text().splitlines()
    rows[3] = "7.250,2.750,3.1416"  # cell (5, 14): the shed
    (d / "drive_west.csv").write_text("\n".join(rows) + "\n")
    with pytest.raises(
        ValueError, match=r"drive_west.csv: pose 2 at \(x=7.250, y=2.750\) m, cell \(5, 14\)"
    ):
        load_scenario(d)


def test_origin_yaw_is_refused(tmp_path):
    with pytest.raises(ValueError, match="yaw 1.5708 is not supported"):
        load_scenario(write(tmp_path, origin=[0.0, 0.0, 1.5708]))
    assert load_scenario(write(tmp_path, origin=[1.0, 2.0, 0.0])).mdp.origin == (1.0, 2.0)


def test_tests_as_a_mapping_names_the_problem(tmp_path):
    spec = {"T1": {"start": [1, 1], "goal": [5, 7]}}
    with pytest.raises(ValueError, match="'tests' must be a list of mappings.*got a dict"):
        load_scenario(write(tmp_path, tests=spec))


def test_npz_features_follow_the_png_rule(tmp_path):
    """One rule for NPZ and PNG features: [0, 1]; 8-bit 0..255 arrays name the file and range."""
    path = write(tmp_path)
    arrays = dict(np.load(tmp_path / "features.npz"))
    arrays["mud"] = arrays["mud"] * 255.0
    np.savez(tmp_path / "features.npz", **arrays)
    with pytest.raises(ValueError, match=r"features.npz: terrain 'mud': values in \[0, 255\]"):
        load_scenario(path)
    arrays["mud"] = arrays["mud"] / 255.0 - 0.5
    np.savez(tmp_path / "features.npz", **arrays)
    with pytest.raises(ValueError, match=r"must be in \[0, 1\]"):
        load_scenario(path)


def test_unreachable_test_is_refused_naming_it(tmp_path):
    scen = make_scenario()
    pas = scen.mdp.passable_np.copy()
    pas[:, 6] = False  # a wall between columns 0-5 and column 7
    pas[5, 6] = True  # with a gap
    mdp = rj.GridMDP(scen.mdp.features_np, pas, resolution=0.5, origin=(10.0, 20.0))
    demos = (rj.Demonstration([(2, c) for c in range(0, 6)]),)
    walled = Scenario("w", TERRAINS, mdp, demos, (TestCase("T9", (1, 1), (0, 7)),), "mud")
    save_scenario(walled, tmp_path)
    assert load_scenario(tmp_path).tests[0].name == "T9"  # through the gap
    pas[5, 6] = False
    walled = Scenario(
        "w", TERRAINS, rj.GridMDP(scen.mdp.features_np, pas), demos, walled.tests, "mud"
    )
    save_scenario(walled, tmp_path)
    with pytest.raises(ValueError, match=r"tests\[0\] \(T9\): the goal \(0, 7\) cannot be reached"):
        load_scenario(tmp_path)


def test_resolution_origin_and_passable_mistakes(tmp_path):
    """'resolution: yes' read as 1 m and 'origin: "00"' as (0, 0), silently; a map YAML given
    as 'passable' was 'cannot read image'; a nav2 map as the passable image is read (grey >=
    128 passable), with a warning that its unknown cells (205) are passable."""
    with pytest.raises(ValueError, match="'resolution' must be a number"):
        load_scenario(write(tmp_path, resolution=True))
    with pytest.raises(ValueError, match="field 'origin' must be"):
        load_scenario(write(tmp_path, origin="00"))
    (tmp_path / "map.yaml").write_text("image: map.pgm\n")
    with pytest.raises(ValueError, match="'passable' names the YAML map.yaml: give the image"):
        load_scenario(write(tmp_path, passable="map.yaml"))
    scen = make_scenario()
    grey = np.where(scen.mdp.passable_np, 254, 0).astype(np.uint8)
    Image.fromarray(grey[::-1]).save(tmp_path / "tri.png")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = load_scenario(write(tmp_path, passable="tri.png"))  # 0 / 254 only: no warning
    np.testing.assert_array_equal(got.mdp.passable_np, scen.mdp.passable_np)
    grey[0, -1] = 205  # a passable cell off every demonstration and test
    assert scen.mdp.passable_np[0, -1]
    Image.fromarray(grey[::-1]).save(tmp_path / "tri.png")
    with pytest.warns(UserWarning, match=r"tri.png: a map_server trinary map .* its 1 unknown"):
        got = load_scenario(write(tmp_path, passable="tri.png"))
    np.testing.assert_array_equal(got.mdp.passable_np, scen.mdp.passable_np)
    Image.fromarray(np.where(grey == 254, 255, grey).astype(np.uint8)[::-1]).save(
        tmp_path / "tri.png"
    )  # free cells painted white: still a map with unknown space
    with pytest.warns(UserWarning, match="its 1 unknown"):
        load_scenario(write(tmp_path, passable="tri.png"))


def test_save_into_a_file_is_refused(tmp_path):
    (tmp_path / "f").write_text("x")
    for target in (tmp_path / "f", tmp_path / "f" / "sub"):
        with pytest.raises(ValueError, match="f exists and is not a folder"):
            save_scenario(make_scenario(), target)


def test_sixteen_bit_images(tmp_path):
    """A 16-bit terrain PNG holding 8-bit values (0..255, as cv2.imwrite of a uint16 copy
    writes) read as v/65535 <= 0.004: the terrain all but vanished from the map and its
    posterior went flat, silently. Refused; a true 16-bit image reads as v/65535."""
    scen = make_scenario()
    path = save_scenario(scen, tmp_path)
    meta = yaml.safe_load(path.read_text())
    for i, t in enumerate(TERRAINS):
        img = (scen.mdp.features_np[..., i] * 255).astype(np.uint8)[::-1]
        Image.fromarray(img).save(tmp_path / f"{t}.png")
    meta["features"] = {t: f"{t}.png" for t in TERRAINS}
    path.write_text(yaml.safe_dump(meta))
    ref = load_scenario(tmp_path).mdp.features_np
    grass = (scen.mdp.features_np[..., 0] * 255).astype(np.uint16)[::-1]
    Image.fromarray(grass).save(tmp_path / "grass.png")  # 8-bit values, 16-bit file
    assert Image.open(tmp_path / "grass.png").mode.startswith("I")
    with pytest.raises(ValueError, match=r"grass.png: a 16-bit image .* at most 255: 8-bit"):
        load_scenario(tmp_path)
    Image.fromarray((grass.astype(np.uint32) * 257).astype(np.uint16)).save(tmp_path / "grass.png")
    np.testing.assert_allclose(load_scenario(tmp_path).mdp.features_np, ref, atol=1e-12)


def test_test_names_are_distinct(tmp_path):
    """Two tests of one name gave two indistinguishable rows in sweep's tests.csv."""
    tests = [{"name": "T", "start": [2, 1], "goal": [2, 5]}, {"start": [2, 1], "goal": [2, 6]}]
    load_scenario(write(tmp_path, tests=tests))  # the second is T2
    tests[1]["name"] = "T"
    with pytest.raises(ValueError, match=r"tests\[1\]: the name 'T' is already tests\[0\]'s"):
        load_scenario(write(tmp_path, tests=tests))
