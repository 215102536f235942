"""Scenarios on disk: terrain maps, obstacles, demonstrations and test start/goal pairs.

A scenario is one YAML file (``scenario.yaml``) next to its data files. Every path in it is
relative to the YAML's folder::

    name: my-yard                 # optional, default: the folder name
    resolution: 0.5               # metres per cell (required)
    origin: [0.0, 0.0]            # x, y in metres of the lower-left corner of cell (0, 0);
                                  # a third value (yaw) must be 0: the grid is axis-aligned
    connectivity: 8               # 8 (default) or 4
    terrains: [grass, asphalt, mud]   # feature names, in this order (required)
    features: features.npz        # an NPZ with one [H, W] array per terrain name ...
    # features: {grass: grass.png, asphalt: asphalt.png, mud: mud.png}   # ... or one PNG each
    passable: passable.png        # optional: a PNG, an NPZ (key "passable", or its only
                                  # array) or {file: x.npz, key: name}; default: the
                                  # "passable" array of the features NPZ, else all passable
    demonstrations:               # CSV files (required, at least one), format of
      - demo_0.csv                # rabrl_jax.scenarios.tracks: header "row,col" (cells) ...
      - drive_1.csv               # ... or "x,y" (metres; extra columns such as yaw ignored)
    tests:                        # optional: a list of start/goal pairs, as [row, col]
      - {name: T1, start: [10, 4], goal: [10, 60]}
    dangerous: mud                # optional: the terrain whose risk (3.15) is reported

Conventions. Grid rows grow with ``y`` and columns with ``x`` (§1). NPZ arrays are in grid
order (row 0 at the origin). PNG images are in the ROS map convention: image row 0 is the top
of the map, so image rows are flipped relative to the grid. A terrain PNG's grey value ``v``
is the feature ``v / 255`` (``v / 65535`` for 16-bit; a 16-bit image whose values are at
most 255, 8-bit values in a 16-bit file, is refused); in a passable PNG, grey ``>= 128``
(white) is passable and darker is an obstacle (a map_server trinary map given as the passable
image is read so, with a warning that its unknown cells, 205, are passable). Feature values,
NPZ and PNG alike, are finite and in ``[0, 1]`` (an NPZ of 8-bit values 0..255 is refused,
naming the file and the range); fractional and multi-hot values are allowed. Pose tracks in
metres are converted to cells with the map's resolution and origin (repeats dropped, gaps
filled along a straight line, :meth:`rabrl_jax.Demonstration.from_poses`).

Loading validates everything and names the file and field that is wrong: an unknown (e.g.
misspelt) field, with the closest known one; a missing file, a shape mismatch, an NPZ array that
is not a listed terrain, a truncated or non-zip NPZ, complex values, a colour PNG whose channels
differ, a demonstration off the map or through an obstacle, a test start or goal on an obstacle.
CSV files may start with a UTF-8 byte-order mark (Excel). Files are read with
``yaml.safe_load`` and ``np.load(allow_pickle=False)`` only.

``load_scenario("village")`` and ``load_scenario("village-small")`` return the built-in
village of :mod:`rabrl_jax.scenarios.village` (§8) instead of reading files
(:mod:`rabrl_jax.scenarios.builtins`).
"""

from __future__ import annotations

import csv
import difflib
import math
import warnings
import zipfile
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import yaml

from rabrl_jax.engine.demonstrations import Demonstration
from rabrl_jax.engine.mdp import GridMDP
from rabrl_jax.nav.costmap_files import read_yaml_mapping
from rabrl_jax.scenarios import builtins
from rabrl_jax.scenarios.tracks import read_track
from rabrl_jax.scenarios.types import Scenario, TestCase

__all__ = ["check_keys", "load_scenario", "save_scenario"]


# ----------------------------------------------------------------------------------------------
# loading

FIELDS = (
    "name",
    "resolution",
    "origin",
    "connectivity",
    "terrains",
    "features",
    "passable",
    "demonstrations",
    "tests",
    "dangerous",
)
"""The fields of ``scenario.yaml``; any other key is refused (a misspelt ``dangerous:`` would
otherwise silently drop the risk metric)."""

TEST_FIELDS = ("name", "start", "goal")
"""The fields of one entry of ``tests``."""


def check_keys(mapping: dict, allowed, where: str) -> None:
    """Refuse keys of a YAML mapping not in ``allowed``, suggesting the closest one (shared
    with the other YAML readers, e.g. the bag pipeline's terrains file).

    Raises:
      ValueError: naming ``where``, the unknown key, the closest allowed one and all of them.
    """
    for key in mapping:
        if key in allowed:
            continue
        close = difflib.get_close_matches(str(key), allowed, n=1, cutoff=0.6)
        hint = f"did you mean '{close[0]}'? " if close else ""
        raise ValueError(
            f"{where}: unknown field '{key}' ({hint}the fields are {', '.join(allowed)})"
        )


def _req(meta: dict, key: str, where: Path):
    if key not in meta:
        raise ValueError(f"{where}: missing required field '{key}'")
    return meta[key]


def _file(base: Path, name, field: str, where: Path) -> Path:
    if not isinstance(name, str) or not name:
        raise ValueError(f"{where}: field '{field}' must be a file name, got {name!r}")
    p = base / name
    if p.is_dir():
        raise ValueError(f"{where}: {field}: {p} is a folder, not a file")
    if not p.is_file():
        raise FileNotFoundError(f"{where}: {field}: file not found: {p}")
    return p


def _check_npz_bytes(path: Path) -> None:
    """Name what a file that is not a zip archive is, before ``np.load`` guesses "pickle"."""
    with open(path, "rb") as fh:
        head = fh.read(8)
    if head[:4] in (b"PK\x03\x04", b"PK\x05\x06"):
        return
    if head[:6] == b"\x93NUMPY":
        what = "a single .npy array, not an NPZ archive (save with np.savez(path, name=array))"
    elif not head:
        what = "empty"
    elif head[:1] == b"\x80":
        what = "pickled data, which is never loaded (save arrays with np.savez)"
    else:
        what = f"not an NPZ (zip) archive: it starts with {head[:4]!r}"
    raise ValueError(f"{path}: {what}")


def _load_npz(path: Path) -> dict[str, np.ndarray]:
    _check_npz_bytes(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            out = {}
            for k in z.files:
                try:
                    out[k] = np.asarray(z[k])
                except ValueError:
                    raise ValueError(
                        f"{path}: array '{k}' holds Python objects (pickled), which are never "
                        "loaded: store numbers"
                    ) from None
            return out
    except zipfile.BadZipFile as e:
        raise ValueError(f"{path}: not a valid NPZ file, truncated or corrupt ({e})") from None
    except (OSError, EOFError) as e:
        raise ValueError(f"{path}: not a valid NPZ file, truncated or corrupt ({e})") from None


def _load_png(path: Path) -> np.ndarray:
    """A greyscale PNG in map convention as a grid-order float array in [0, 1]."""
    from PIL import Image

    try:
        im = Image.open(path)
        im.load()
    except OSError as e:
        raise ValueError(f"{path}: cannot read image ({e})") from None
    if im.mode in ("I;16", "I;16B", "I;16L", "I"):
        raw = np.asarray(im, dtype=np.float64)
        top = float(raw.max(initial=0.0))
        if 1.0 < top <= 255.0:  # 8-bit values in a 16-bit file: every value would read ~0
            raise ValueError(
                f"{path}: a 16-bit image (mode {im.mode}) whose values are at most {top:g}: "
                "8-bit values saved as 16-bit, which read as v/65535 <= 0.004; save it as an "
                "8-bit greyscale PNG (mode L) or scale its values to 0..65535"
            )
        a = raw / 65535.0
    elif im.mode in ("L", "1"):
        a = np.asarray(im.convert("L"), dtype=np.float64) / 255.0
    else:
        a = _grey_of_colour(im, path) / 255.0
    return a[::-1].copy()


def _grey_of_colour(im, path: Path) -> np.ndarray:
    """The grey values of a colour (RGB, RGBA, palette, ...) image whose channels are equal and
    that is opaque; anything else is refused instead of being silently turned grey."""
    rgba = np.asarray(im.convert("RGBA"))
    if np.any(rgba[..., 3] != 255):
        raise ValueError(
            f"{path}: the image (mode {im.mode}) has transparent pixels; save it as an opaque "
            "greyscale PNG (mode L)"
        )
    r, g, b = rgba[..., 0], rgba[..., 1], rgba[..., 2]
    if np.any(r != g) or np.any(r != b):
        n = int(np.sum((r != g) | (r != b)))
        pixels = f"{n} pixel{'s' if n != 1 else ''}"
        raise ValueError(
            f"{path}: a colour image (mode {im.mode}, {pixels} with unequal red, green and "
            "blue): the feature of a cell is its grey value, so save it as a greyscale PNG "
            "(mode L or 16-bit I;16)"
        )
    return r.astype(np.float64)


def _check_array(a: np.ndarray, label: str, shape=None) -> np.ndarray:
    if a.ndim != 2:
        raise ValueError(f"{label}: expected a 2-D [H, W] array, got shape {list(a.shape)}")
    if shape is not None and a.shape != tuple(shape):
        raise ValueError(
            f"{label}: shape {list(a.shape)} does not match the map's {[int(v) for v in shape]}"
        )
    if np.iscomplexobj(a):
        raise ValueError(f"{label}: complex values (dtype {a.dtype}); features must be real")
    if not (np.issubdtype(a.dtype, np.number) or a.dtype == np.bool_):
        raise ValueError(f"{label}: expected numbers, got dtype {a.dtype}")
    a = a.astype(np.float64)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{label}: contains NaN or inf")
    return a


FEATURE_RANGE = (0.0, 1.0)
"""Feature values of a scenario file, NPZ and PNG alike (a PNG's grey ``v`` is ``v / 255``)."""


def _check_range(a: np.ndarray, label: str) -> np.ndarray:
    """Refuse features outside :data:`FEATURE_RANGE` (``1e-6`` slack), e.g. 8-bit 0..255."""
    lo, hi = FEATURE_RANGE
    amin, amax = float(a.min(initial=lo)), float(a.max(initial=hi))
    if amin < lo - 1e-6 or amax > hi + 1e-6:
        hint = " (8-bit grey values? divide them by 255)" if amax > 2 else ""
        raise ValueError(
            f"{label}: values in [{amin:g}, {amax:g}]: features must be in [{lo:g}, {hi:g}], "
            f"for NPZ arrays as for PNG images (grey v reads as v/255){hint}"
        )
    return a


def _check_terrain_keys(keys, terrains, where: str, noun: str) -> None:
    """Every key of the features (NPZ arrays or the mapping's entries) is a listed terrain, and
    every terrain has one (``noun``: "array" or "file")."""
    unknown = [k for k in keys if k not in terrains]
    if unknown:
        what = f"{noun} '{unknown[0]}'" if noun == "array" else f"'{unknown[0]}'"
        raise ValueError(f"{where}: {what} is not a terrain listed in 'terrains' {list(terrains)}")
    missing = [t for t in terrains if t not in keys]
    if missing:
        raise ValueError(f"{where}: no {noun} for terrain '{missing[0]}'")


def _features(meta, terrains, base: Path, where: Path):
    spec = _req(meta, "features", where)
    extra = {}
    if isinstance(spec, str):
        path = _file(base, spec, "features", where)
        arrays = _load_npz(path)
        _check_terrain_keys([k for k in arrays if k != "passable"], terrains, f"{path}", "array")
        shape = None
        chans = []
        for t in terrains:
            label = f"{path}: terrain '{t}'"
            a = _check_range(_check_array(arrays[t], label, shape), label)
            shape = a.shape
            chans.append(a)
        if "passable" in arrays:
            extra["passable"] = (arrays["passable"], f"{path}: array 'passable'")
    elif isinstance(spec, dict):
        _check_terrain_keys(spec, terrains, f"{where}: features", "file")
        shape = None
        chans = []
        for t in terrains:
            path = _file(base, spec[t], f"features.{t}", where)
            a = _check_range(_check_array(_load_png(path), f"{path}", shape), f"{path}")
            shape = a.shape
            chans.append(a)
    else:
        raise ValueError(
            f"{where}: field 'features' must be an NPZ file name or a mapping terrain -> PNG"
        )
    return np.stack(chans, axis=-1), extra


def _passable(meta, base: Path, where: Path, shape, extra) -> np.ndarray:
    spec = meta.get("passable")
    if spec is None:
        if "passable" not in extra:
            return np.ones(shape, bool)
        a, label = extra["passable"]
        return _check_array(a, label, shape) > 0.5
    if isinstance(spec, dict):
        check_keys(spec, ("file", "key"), f"{where}: passable")
        path = _file(base, spec.get("file"), "passable.file", where)
        key = spec.get("key", "passable")
        arrays = _load_npz(path)
        if key not in arrays:
            raise ValueError(f"{path}: no array '{key}' (passable.key)")
        return _check_array(arrays[key], f"{path}: array '{key}'", shape) > 0.5
    path = _file(base, spec, "passable", where)
    if path.suffix.lower() in (".yaml", ".yml"):
        raise ValueError(
            f"{where}: field 'passable' names the YAML {path.name}: give the image (PNG/PGM) "
            "or NPZ array itself"
        )
    if path.suffix.lower() == ".npz":
        arrays = _load_npz(path)
        if "passable" in arrays:
            key = "passable"
        elif len(arrays) == 1:
            (key,) = arrays
        else:
            raise ValueError(f"{path}: expected an array 'passable' (or a single array)")
        return _check_array(arrays[key], f"{path}: array '{key}'", shape) > 0.5
    grey = _check_array(_load_png(path), str(path), shape)
    _warn_trinary_passable(grey, path)
    return grey >= 128 / 255 - 1e-9


def _warn_trinary_passable(grey: np.ndarray, path: Path) -> None:
    """A passable image holding only a map_server trinary map's values (0 occupied, 205
    unknown, 254 free; 255 free once edited) with some 205: its unknown cells read as
    passable (grey >= 128)."""
    pix = np.rint(grey * 255)
    seen = {int(v) for v in np.unique(pix)}
    if 205 in seen and seen <= {0, 205, 254, 255}:
        n = int(np.sum(pix == 205))
        warnings.warn(
            f"{path}: a map_server trinary map (0 occupied, 205 unknown, 254 free): its {n} "
            "unknown cell(s) read as passable (grey >= 128); paint them black (0) if the robot "
            "must not enter them",
            UserWarning,
            stacklevel=2,
        )


def _demo(path: Path, index: int, mdp: GridMDP) -> Demonstration:
    track = read_track(path)  # its errors name the file and line
    try:
        if track.units == "cells":
            demo = Demonstration(track.cells)
        else:
            demo = Demonstration.from_poses(
                track.values,
                resolution=mdp.resolution,
                origin=mdp.origin,
                connectivity=mdp.connectivity,
                passable=mdp.passable_np,
            )
        mdp.validate(demo, index)
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
    return demo


def _cell(value, label: str, mdp: GridMDP) -> tuple[int, int]:
    try:
        r, c = value
        if int(r) != r or int(c) != c:
            raise TypeError
        r, c = int(r), int(c)
    except (TypeError, ValueError):
        raise ValueError(f"{label} must be [row, col] integers, got {value!r}") from None
    H, W = mdp.shape
    if not (0 <= r < H and 0 <= c < W):
        raise ValueError(f"{label} {(r, c)} is off the {H}x{W} map")
    if not mdp.passable_np[r, c]:
        raise ValueError(f"{label} {(r, c)} is on an obstacle")
    return r, c


def _check_reachable(tests, mdp: GridMDP, where: Path) -> None:
    """Refuse a test whose goal no path of passable cells (8 neighbours, as the planner
    moves) reaches from its start, naming it."""
    if not tests:
        return
    from scipy import ndimage

    labels = ndimage.label(mdp.passable_np, structure=np.ones((3, 3)))[0]
    for i, t in enumerate(tests):
        if labels[t.start] != labels[t.goal]:
            raise ValueError(
                f"{where}: tests[{i}] ({t.name}): the goal {t.goal} cannot be reached from the "
                f"start {t.start} (obstacles separate them)"
            )


def _tests(meta: dict, p: Path, mdp: GridMDP) -> list[TestCase]:
    """The ``tests`` field: a list of ``{name, start, goal}``, every start and goal passable
    and every goal reachable from its start."""
    tests = []
    spec = meta.get("tests") or []
    if not isinstance(spec, list):
        raise ValueError(
            f"{p}: field 'tests' must be a list of mappings, one per test "
            f"('- {{name: T1, start: [row, col], goal: [row, col]}}'), got a "
            f"{type(spec).__name__}"
        )
    for i, t in enumerate(spec):
        if not isinstance(t, dict):
            raise ValueError(f"{p}: tests[{i}] must be a mapping with name, start, goal")
        check_keys(t, TEST_FIELDS, f"{p}: tests[{i}]")
        tname = str(t.get("name", f"T{i + 1}"))
        same = [j for j, u in enumerate(tests) if u.name == tname]
        if same:  # the tables (sweep's tests.csv, the demo's) would hold two rows of one name
            raise ValueError(f"{p}: tests[{i}]: the name {tname!r} is already tests[{same[0]}]'s")
        start = _cell(_req(t, "start", p), f"{p}: tests[{i}] ({tname}) start", mdp)
        goal = _cell(_req(t, "goal", p), f"{p}: tests[{i}] ({tname}) goal", mdp)
        tests.append(TestCase(tname, start, goal))
    _check_reachable(tests, mdp, p)
    return tests


def load_scenario(path_or_name, *, dtype=jnp.float32) -> Scenario:
    """Load a scenario (see the module docstring for the format).

    Args:
      path_or_name: a scenario ``.yaml`` file, a folder holding ``scenario.yaml``, or a
        built-in name (``"village"``, ``"village-small"``).
      dtype: dtype of the :class:`GridMDP` (float32 default).

    Returns:
      :class:`Scenario`.

    Raises:
      FileNotFoundError: a missing scenario or data file.
      ValueError: anything malformed, with the file and field.
    """
    if isinstance(path_or_name, str) and path_or_name in builtins.BUILTIN_SCENARIOS:
        return builtins.builtin_scenario(path_or_name, dtype=dtype)
    p = Path(path_or_name)
    if p.is_dir():
        p = p / "scenario.yaml"
    if not p.is_file():
        raise FileNotFoundError(
            f"scenario not found: {p} (give a scenario .yaml, a folder with scenario.yaml, or "
            f"one of {', '.join(builtins.BUILTIN_SCENARIOS)})"
        )
    meta = read_yaml_mapping(p, "a mapping of scenario fields")
    check_keys(meta, FIELDS, str(p))
    base = p.parent
    name = str(meta.get("name", base.name))
    terrains = _req(meta, "terrains", p)
    if (
        not isinstance(terrains, list)
        or not terrains
        or not all(isinstance(t, str) and t for t in terrains)
    ):
        raise ValueError(f"{p}: field 'terrains' must be a non-empty list of names")
    if len(set(terrains)) != len(terrains):
        raise ValueError(f"{p}: field 'terrains' has repeated names: {terrains}")
    if "passable" in terrains:
        raise ValueError(f"{p}: 'passable' cannot be a terrain name")
    try:
        res = _req(meta, "resolution", p)
        if isinstance(res, bool):  # 'resolution: yes' would read as 1 m
            raise TypeError
        res = float(res)
    except (TypeError, ValueError):
        raise ValueError(f"{p}: field 'resolution' must be a number") from None
    if not (res > 0 and math.isfinite(res)):
        raise ValueError(f"{p}: field 'resolution' must be positive, got {res}")
    origin = meta.get("origin", [0.0, 0.0])
    try:
        if not isinstance(origin, (list, tuple)):  # a string would read character by character
            raise TypeError
        origin = tuple(float(v) for v in origin)
        if len(origin) not in (2, 3):
            raise ValueError
    except (TypeError, ValueError):
        raise ValueError(f"{p}: field 'origin' must be [x, y], got {origin!r}") from None
    if len(origin) == 3 and origin[2] != 0.0:
        raise ValueError(
            f"{p}: field 'origin': yaw {origin[2]:g} is not supported: the grid is "
            "axis-aligned; rotate the maps instead and write [x, y] (or yaw 0)"
        )
    conn = meta.get("connectivity", 8)
    if conn not in (4, 8):
        raise ValueError(f"{p}: field 'connectivity' must be 4 or 8, got {conn!r}")
    feats, extra = _features(meta, terrains, base, p)
    passable = _passable(meta, base, p, feats.shape[:2], extra)
    try:
        mdp = GridMDP(feats, passable, conn, dtype=dtype, resolution=res, origin=tuple(origin[:2]))
    except ValueError as e:
        raise ValueError(f"{p}: {e}") from None
    dem = _req(meta, "demonstrations", p)
    if isinstance(dem, str):
        dem = [dem]
    if not isinstance(dem, list) or not dem:
        raise ValueError(f"{p}: field 'demonstrations' must be a non-empty list of CSV files")
    demos = tuple(
        _demo(_file(base, f, f"demonstrations[{i}]", p), i, mdp) for i, f in enumerate(dem)
    )
    tests = _tests(meta, p, mdp)
    dangerous = meta.get("dangerous")
    if dangerous is not None and dangerous not in terrains:
        raise ValueError(f"{p}: field 'dangerous': '{dangerous}' is not one of {terrains}")
    files = _input_files(meta, base, p)
    return Scenario(name, tuple(terrains), mdp, demos, tuple(tests), dangerous, files)


def _input_files(meta: dict, base: Path, p: Path) -> tuple[Path, ...]:
    """The resolved paths of every file a loaded scenario was read from (its fields were
    checked by then)."""
    names = []
    feats = meta["features"]
    names += [feats] if isinstance(feats, str) else list(feats.values())
    passable = meta.get("passable")
    if isinstance(passable, dict):
        names.append(passable["file"])
    elif passable is not None:
        names.append(passable)
    dem = meta["demonstrations"]
    names += [dem] if isinstance(dem, str) else list(dem)
    return (p.resolve(), *((base / n).resolve() for n in names))


# ----------------------------------------------------------------------------------------------
# saving


def save_scenario(scenario: Scenario, directory) -> Path:
    """Write a scenario as ``scenario.yaml``, ``features.npz`` (one array per terrain plus
    ``passable``) and ``demo_<i>.csv`` (``row,col``) into ``directory``.

    Returns:
      The path of ``scenario.yaml``.

    Raises:
      ValueError: when ``directory`` or a folder above it exists as a file (before writing).
    """
    d = Path(directory)
    for folder in (d, *d.parents):
        if folder.exists() and not folder.is_dir():
            raise ValueError(
                f"cannot save the scenario in {d}: {folder} exists and is not a folder"
            )
    d.mkdir(parents=True, exist_ok=True)
    mdp = scenario.mdp
    arrays = {t: mdp.features_np[..., i] for i, t in enumerate(scenario.terrains)}
    arrays["passable"] = mdp.passable_np
    np.savez_compressed(d / "features.npz", **arrays)
    names = []
    for i, demo in enumerate(scenario.demos):
        name = f"demo_{i}.csv"
        with open(d / name, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["row", "col"])
            w.writerows(demo.cells.tolist())
        names.append(name)
    meta = {
        "name": scenario.name,
        "resolution": mdp.resolution,
        "origin": [float(v) for v in mdp.origin],
        "connectivity": mdp.connectivity,
        "terrains": list(scenario.terrains),
        "features": "features.npz",
        "demonstrations": names,
        "tests": [
            {"name": t.name, "start": [int(v) for v in t.start], "goal": [int(v) for v in t.goal]}
            for t in scenario.tests
        ],
    }
    if scenario.dangerous is not None:
        meta["dangerous"] = scenario.dangerous
    path = d / "scenario.yaml"
    path.write_text(yaml.safe_dump(meta, sort_keys=False))
    return path
