"""Costmap files in the ROS map-server / nav2 convention (§7), and safe YAML reading.

Files: an 8-bit image (PGM or PNG) plus a YAML file as read by nav2's ``map_server`` (and the
ROS 1 ``map_server``)::

    image: costmap.pgm
    mode: raw              # pixel values are occupancy values, as below
    resolution: 0.5        # metres per cell
    origin: [0.0, 0.0, 0.0]  # x, y, yaw of the LOWER-LEFT pixel
    negate: 0
    occupied_thresh: 0.65
    free_thresh: 0.196
    cost_min: 1.0          # extra keys (ignored by ROS): the float cost of pixel value 0
    cost_max: 4.0          # ... and of pixel value 99
    traversal_max: 99      # ... the pixel value of cost_max
    unknown_cost: 4.0      # ... the (risk-averse) cost of the unknown cells (pixel 255)

Pixel values: ``0 .. 99`` traversal cost (linear between ``cost_min`` and ``cost_max``, 0 the
cheapest), ``100`` obstacle, ``255`` unknown. With ``mode: raw`` nav2's map_server keeps a pixel
value in ``0..100`` as the occupancy value and turns anything above 100 into unknown (-1); its
costmap's static layer then reads these as meant with these parameters of the costmap node
(they are costmap-wide, not under the layer's name; shown for nav2's global costmap)::

    global_costmap:
      global_costmap:
        ros__parameters:
          plugins: ["static_layer", ...]
          static_layer:
            plugin: "nav2_costmap_2d::StaticLayer"
          trinary_costmap: false      # keep 0..99 as costs (scaled to 0..251), not free/lethal
          track_unknown_space: true   # unknown (255 in the file, -1 on /map) stays unknown
          lethal_cost_threshold: 100  # 100 (an obstacle) is lethal
          unknown_cost_value: -1      # the default: what map_server makes of 255

Image row 0 is the top of the map (highest ``y``), so image rows are flipped relative to the
grid, whose row 0 is at the origin.
"""

from __future__ import annotations

import difflib
import math
import os
import warnings
from pathlib import Path

import numpy as np
import yaml

from rabrl_jax.engine.validation import bool_mask
from rabrl_jax.nav.costmap import Costmap, check_mask

__all__ = [
    "save_costmap",
    "load_costmap",
    "read_yaml_mapping",
    "LETHAL",
    "UNKNOWN",
    "MAX_TRAVERSAL",
]

MAX_TRAVERSAL = 99
"""Largest pixel value of a traversable cell (nav2 raw mode keeps ``0..100``)."""
LETHAL = 100
"""Pixel value of an obstacle: nav2's occupied value, lethal at ``lethal_cost_threshold: 100``."""
UNKNOWN = 255
"""Pixel value of an unknown cell: above 100, nav2's raw mode reads it as unknown (-1)."""


def read_yaml_mapping(path: Path, expected: str) -> dict:
    """``yaml.safe_load`` of ``path``, which must hold a mapping.

    Args:
      path: an existing file.
      expected: what the mapping is, for the error message (e.g. ``"a mapping of scenario
        fields"``).

    Raises:
      ValueError: naming the file when it is a folder, binary (an image given for its YAML),
        not valid YAML or not a mapping.
    """
    if Path(path).is_dir():
        raise ValueError(f"{path}: a folder, not a YAML file (expected {expected})")
    data = Path(path).read_bytes()
    try:
        if b"\x00" in data:
            raise UnicodeDecodeError("utf-8", data, 0, 1, "NUL byte")
        meta = yaml.safe_load(data.decode("utf-8"))
    except UnicodeDecodeError:
        raise ValueError(
            f"{path}: not a text (YAML) file: it holds binary data, such as an image "
            f"(expected {expected})"
        ) from None
    except yaml.YAMLError as e:
        raise ValueError(f"{path}: not valid YAML ({str(e).splitlines()[0]})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: expected {expected}")
    return meta


def _encode(cost: np.ndarray, passable: np.ndarray, unknown: np.ndarray, value_range=None):
    """``(image [H, W] uint8, lo, hi, unknown_cost)``: traversal ``0..99``, obstacle 100,
    unknown 255 (grid orientation; the caller flips rows). ``lo``, ``hi`` (the costs of pixels
    0 and 99) are ``value_range`` or the smallest and largest traversal cost."""
    trav = passable & np.isfinite(cost) & ~unknown
    vals = cost[trav]
    if value_range is not None:
        lo, hi = value_range
    else:
        lo = float(vals.min()) if vals.size else 1.0
        hi = float(vals.max()) if vals.size else lo + 1.0
        if hi <= lo:
            hi = lo + 1.0
    img = np.full(cost.shape, LETHAL, np.uint8)
    scaled = np.rint((cost[trav] - lo) / (hi - lo) * MAX_TRAVERSAL)
    img[trav] = np.clip(scaled, 0, MAX_TRAVERSAL).astype(np.uint8)
    img[unknown] = UNKNOWN
    given = cost[unknown & np.isfinite(cost)]
    unknown_cost = float(given.max()) if given.size else hi
    return img, lo, hi, unknown_cost


def save_costmap(
    path_stem,
    cost,
    passable=None,
    resolution: float = 1.0,
    origin=(0.0, 0.0),
    *,
    image_format: str = "pgm",
    unknown=None,
    value_range=None,
) -> Path:
    """Write a costmap as ``<path_stem>.pgm`` (or ``.png``) plus ``<path_stem>.yaml`` (§7).

    Pixel values as nav2 reads them in ``mode: raw`` (module docstring): traversal costs
    ``0..99`` (linear between the smallest and largest known traversal cost), obstacles
    ``100``, unknown cells ``255``.

    Args:
      path_stem: file path without extension; folders are created.
      cost: ``[H, W]`` costs; ``inf`` is lethal, NaN unknown.
      passable: optional ``[H, W]`` bool; impassable cells are lethal.
      resolution: metres per cell.
      origin: ``(x, y)`` of the lower-left corner of cell ``(0, 0)`` (the lower-left pixel).
      image_format: ``"pgm"`` or ``"png"``.
      unknown: optional ``[H, W]`` bool mask of unknown (never observed) passable cells,
        written as 255; the largest of their costs is recorded as ``unknown_cost`` (the cost
        :func:`load_costmap` gives them; ``cost_max`` when they have none).
      value_range: optional ``(lo, hi)``, ``lo < hi``: fixed costs of pixels 0 and 99 (the
        YAML's ``cost_min`` and ``cost_max``) instead of the smallest and largest traversal
        cost, for a layer of absolute values (e.g. an entropy in ``[0, 1]``); every finite
        cost must lie in ``[lo, hi]`` (and may then be 0).

    Returns:
      The YAML path.

    Raises:
      ValueError: on bad shapes, a cost <= 0 (or ``-inf``), a non-positive resolution, an
        origin that is not two finite numbers (or three with yaw 0), an unknown image format,
        or a folder of ``path_stem`` that exists as a file; nothing is written then.
    """
    from PIL import Image

    c = np.asarray(cost, dtype=np.float64)
    if c.ndim != 2:
        raise ValueError(f"cost must have shape [H, W], got {list(c.shape)}")
    pas = np.ones(c.shape, bool) if passable is None else bool_mask(passable, "passable")
    if pas.shape != c.shape:
        raise ValueError(
            f"passable must have shape {list(c.shape)} like cost, got {list(pas.shape)}"
        )
    pas = pas & ~np.isposinf(c)
    vr = _check_value_range(value_range, c[pas & np.isfinite(c)])
    bad = pas & np.isfinite(c) & (c <= 0) if vr is None else np.zeros(c.shape, bool)
    if bad.any():
        r, col = (int(v) for v in np.argwhere(bad)[0])
        raise ValueError(
            f"cost must be positive where finite (a planner needs positive costs; inf is "
            f"lethal, NaN unknown): {int(bad.sum())} cell(s) <= 0, e.g. ({r}, {col}) = "
            f"{c[r, col]:g}"
        )
    if np.isneginf(c).any():
        raise ValueError("cost must not be -inf (inf is lethal, NaN unknown)")
    unk = np.zeros(c.shape, bool) if unknown is None else check_mask(unknown, c.shape, "unknown")
    unk = pas & (unk | np.isnan(c))
    if not (float(resolution) > 0 and math.isfinite(float(resolution))):
        raise ValueError(f"resolution must be positive, got {resolution!r}")
    fmt = image_format.lower().lstrip(".")
    if fmt not in ("pgm", "png"):
        raise ValueError(f"image_format must be 'pgm' or 'png', got {image_format!r}")
    x0, y0 = _save_origin(origin)
    stem = Path(path_stem)
    for folder in (stem.parent, *stem.parent.parents):
        if folder.exists() and not folder.is_dir():
            raise ValueError(f"cannot write {stem}: {folder} exists and is not a folder")
    stem.parent.mkdir(parents=True, exist_ok=True)
    img, lo, hi, unknown_cost = _encode(c, pas, unk, vr)
    image_path = stem.with_name(stem.name + "." + fmt)
    meta = {
        "image": image_path.name,
        "mode": "raw",
        "resolution": float(resolution),
        "origin": [x0, y0, 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
        "cost_min": lo,
        "cost_max": hi,
        "traversal_max": MAX_TRAVERSAL,
        "unknown_cost": unknown_cost,
    }
    yaml_path = stem.with_name(stem.name + ".yaml")
    _write_pair(image_path, Image.fromarray(img[::-1].copy(), mode="L"), yaml_path, meta)
    return yaml_path


def _write_pair(image_path: Path, image, yaml_path: Path, meta: dict) -> None:
    """Write the image and its YAML under temporary names, then rename both over the final
    names (image first): an error or Ctrl-C while writing leaves the previous pair as it was
    and no half-written file (it left a truncated image, or a new image beside an old YAML)."""
    suffix = f".{os.getpid()}.tmp"
    tmps = (
        image_path.with_name(image_path.name + suffix),
        yaml_path.with_name(yaml_path.name + suffix),
    )
    try:
        image.save(tmps[0], format="PNG" if image_path.suffix == ".png" else "PPM")
        tmps[1].write_text(yaml.safe_dump(meta, sort_keys=False))
        os.replace(tmps[0], image_path)
        os.replace(tmps[1], yaml_path)
    finally:
        for t in tmps:
            t.unlink(missing_ok=True)


def _save_origin(origin) -> tuple[float, float]:
    """``(x, y)`` of ``origin``: two finite numbers, or three with yaw 0 (the grid is
    axis-aligned; :func:`load_costmap` refuses any other yaw)."""
    return _origin_xy(
        origin,
        f"origin must be (x, y) in metres, got {origin!r}",
        f"origin must be (x, y), two finite numbers in metres, got {origin!r}",
        lambda y: f"origin yaw {y:g} is not supported: the grid is axis-aligned (give (x, y))",
    )


def _origin_xy(origin, not_numbers: str, bad: str, yaw) -> tuple[float, float]:
    """``(x, y)`` of ``origin`` (two or three finite numbers, the third a yaw of 0), raising
    ``ValueError(not_numbers)``, ``ValueError(bad)`` or ``ValueError(yaw(the yaw))``."""
    try:
        vals = [float(v) for v in origin]
    except (TypeError, ValueError):
        raise ValueError(not_numbers) from None
    if len(vals) not in (2, 3) or not all(math.isfinite(v) for v in vals):
        raise ValueError(bad)
    if len(vals) == 3 and vals[2] != 0.0:
        raise ValueError(yaw(vals[2]))
    return vals[0], vals[1]


def _check_value_range(value_range, finite_costs: np.ndarray):
    """``None``, or ``(lo, hi)`` as floats after checking ``lo < hi`` (finite) and that
    every finite cost lies in ``[lo, hi]``."""
    if value_range is None:
        return None
    try:
        lo, hi = (float(v) for v in value_range)
    except (TypeError, ValueError):
        raise ValueError(f"value_range must be (lo, hi), got {value_range!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"value_range must be finite with lo < hi, got {value_range!r}")
    if finite_costs.size and (finite_costs.min() < lo or finite_costs.max() > hi):
        raise ValueError(
            f"costs span [{finite_costs.min():g}, {finite_costs.max():g}], outside "
            f"value_range [{lo:g}, {hi:g}]"
        )
    return lo, hi


MAP_FIELDS = ("image", "mode", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")
"""The fields nav2's map_server reads from a map YAML (it ignores any other key)."""


def _refuse_misspelt_fields(meta: dict, path: Path) -> None:
    """A key that is not a map_server field but close to one the file lacks (``mdoe: raw``)
    is a typo: map_server would ignore it and use the default (``mode: trinary``), reading the
    image by another rule. Other extra keys (this module's cost fields, other tools') pass."""
    if "image" not in meta and not difflib.get_close_matches("image", map(str, meta), cutoff=0.6):
        raise ValueError(
            f"{path}: no field 'image': not a map_server map YAML (it has "
            f"{', '.join(map(str, list(meta)[:4]))}{', ...' if len(meta) > 4 else ''})"
        )
    absent = [k for k in MAP_FIELDS if k not in meta]
    for key in meta:
        if key in MAP_FIELDS or key in RAW_FIELDS:
            continue
        close = difflib.get_close_matches(str(key), absent, n=1, cutoff=0.6)
        if close:
            raise ValueError(
                f"{path}: unknown field '{key}': did you mean '{close[0]}'? (map_server ignores "
                f"unknown keys, so the file would be read without '{close[0]}')"
            )


def _thresholds(meta: dict, path: Path) -> tuple[float, float]:
    """``(free_thresh, occupied_thresh)``: numbers in ``[0, 1]`` with ``free < occupied``, the
    rule nav2's map_saver enforces (its map_server does not check, and with swapped values
    reads occupied before free, unlike a reader that tests free first)."""
    out = []
    for key in ("free_thresh", "occupied_thresh"):
        v = _field(meta, key, path)
        try:
            if isinstance(v, bool):
                raise TypeError
            f = float(v)
        except (TypeError, ValueError):
            raise ValueError(
                f"{path}: field '{key}' must be a number in [0, 1], got {v!r}"
            ) from None
        if not 0.0 <= f <= 1.0:
            raise ValueError(f"{path}: field '{key}' must be in [0, 1], got {f:g}")
        out.append(f)
    free, occ = out
    if not free < occ:
        raise ValueError(
            f"{path}: free_thresh {free:g} must be below occupied_thresh {occ:g} (swapped?): "
            "a cell whose occupancy (1 - grey/255; grey/255 with negate) is above "
            "occupied_thresh is an obstacle, one below free_thresh free (nav2's defaults: "
            "free_thresh 0.25 (0.196 in its examples), occupied_thresh 0.65)"
        )
    return free, occ


def _field(meta: dict, key: str, path: Path):
    if key not in meta:
        raise ValueError(f"{path}: missing field '{key}'")
    return meta[key]


_TRUE = ("1", "true", "yes", "on", "y")
_FALSE = ("0", "false", "no", "off", "n")


def _negate(meta: dict, path: Path) -> bool:
    """``negate`` as nav2 reads it: an integer, else a YAML boolean (``yes``/``no``, ...)."""
    v = meta.get("negate", 0)
    if isinstance(v, bool):
        return v
    if isinstance(v, int):
        return v != 0
    text = str(v).strip().lower()
    if text in _TRUE or text in _FALSE:
        return text in _TRUE
    raise ValueError(f"{path}: field 'negate' must be 0, 1, true or false, got {v!r}")


def _origin(meta: dict, path: Path) -> tuple[float, float]:
    field = _field(meta, "origin", path)
    return _origin_xy(
        field,
        f"{path}: field 'origin' must be [x, y, yaw], got {field!r}",
        f"{path}: field 'origin' must be [x, y, yaw] (finite), got {field}",
        lambda y: (
            f"{path}: origin yaw {y:g} is not supported: the grid is axis-aligned; "
            "rotate the map image instead and write yaw 0"
        ),
    )


def _read_grey(image: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """``([H, W] uint8 pixel values, [H, W] uint8 alpha or None)`` (row 0 at the top), as
    nav2 reads them: the mean of the colour channels; a colour image whose channels differ is
    refused. The alpha is ``None`` for an image without an alpha channel."""
    from PIL import Image

    try:
        with Image.open(image) as im:
            mode = im.mode
            has_alpha = "A" in im.getbands() or "transparency" in im.info
            if mode in ("I;16", "I;16B", "I;16L", "I"):  # converting would clip at 255
                return _grey_of_16_bit(np.asarray(im, dtype=np.float64), image, mode), None
            if mode in ("L", "1"):
                arr = np.asarray(im.convert("L"))
            else:
                arr = np.asarray(im.convert("RGBA"))
    except OSError as e:
        raise ValueError(f"{image}: cannot read image ({e})") from None
    if arr.ndim == 2:
        return arr.astype(np.uint8), None
    if np.any(arr[..., 0] != arr[..., 1]) or np.any(arr[..., 0] != arr[..., 2]):
        raise ValueError(
            f"{image}: a colour image (mode {mode}) with differing channels; a costmap image "
            "must be greyscale (one value per cell)"
        )
    alpha = arr[..., 3].astype(np.uint8) if has_alpha else None
    return arr[..., 0].astype(np.uint8), alpha


def _grey_of_16_bit(raw: np.ndarray, image: Path, mode: str) -> np.ndarray:
    """The 8-bit values nav2 reads from a 16-bit image: its shade ``v / 65535`` times 255,
    rounded (Pillow's conversion to 8 bits clips instead, so ``v = 5000`` read as 255)."""
    if raw.size and (raw.min() < 0 or raw.max() > 65535):
        raise ValueError(f"{image}: values outside 0..65535 in a mode {mode} image")
    return np.rint(raw * (255.0 / 65535.0)).astype(np.uint8)


LEGACY_TRAVERSAL_MAX = 252
"""Largest traversal pixel of the files written before the nav2 encoding (0..252 traversal,
253 inscribed, 254 lethal, 255 unknown: ``costmap_2d``'s internal values)."""


def _decode_legacy(pix: np.ndarray, meta: dict, path: Path):
    """``(cost, unknown)`` of a file in the old encoding (``cost_min`` without
    ``traversal_max``), with a warning: nav2 reads such a file wrongly (every value above 100,
    obstacles included, becomes unknown)."""
    warnings.warn(
        f"{path}: old costmap encoding (0..252, 254 lethal) that nav2 misreads as unknown; "
        "read as written, but write it again (rabrl fit) for nav2",
        UserWarning,
        stacklevel=4,
    )
    lo = float(meta["cost_min"])
    hi = float(meta.get("cost_max", lo + LEGACY_TRAVERSAL_MAX))
    cost = lo + pix.astype(np.float64) / LEGACY_TRAVERSAL_MAX * (hi - lo)
    unknown = pix == 255
    cost[pix > LEGACY_TRAVERSAL_MAX] = np.inf
    cost[unknown] = hi
    return cost, unknown


TRINARY_PIXELS = frozenset({0, 205, 254})
"""The pixel values of a map_server trinary map (occupied, unknown, free)."""


def _refuse_trinary_as_raw(pix: np.ndarray, path: Path) -> None:
    """A ``mode: raw`` file whose pixels are only ``0``, ``205`` and ``254`` (with ``254``) is
    almost surely a trinary map with the wrong mode: read raw, its occupied cells (0) would be
    the cheapest terrain and its free cells unknown."""
    seen = {int(v) for v in np.unique(pix)}
    if seen <= TRINARY_PIXELS and 254 in seen and len(seen) > 1:
        raise ValueError(
            f"{path}: 'mode: raw' but the image holds only the pixel values "
            f"{sorted(seen)} of a trinary map_server map (0 occupied, 205 unknown, 254 free); "
            "read raw, its obstacles would cost the least: set 'mode: trinary'"
        )


RAW_FIELDS = ("cost_min", "cost_max", "traversal_max", "unknown_cost")
"""Fields :func:`save_costmap` writes for a ``mode: raw`` costmap; map_server ignores them."""


def _warn_raw_fields(meta: dict, mode: str, path: Path) -> None:
    """A ``trinary`` / ``scale`` file that carries this project's raw-mode cost fields was
    almost surely written for ``mode: raw`` and had its mode changed: read with thresholds (as
    nav2 would read it), its cheapest cells become obstacles. Warn, naming the fields."""
    present = [k for k in RAW_FIELDS if k in meta]
    if present:
        warnings.warn(
            f"{path}: 'mode: {mode}' but the file carries the raw-mode cost fields "
            f"{', '.join(present)} of a costmap written for 'mode: raw'; read with thresholds "
            "(as nav2 reads it) its cheapest cells become obstacles: set 'mode: raw' if the "
            "pixels are costs",
            UserWarning,
            stacklevel=3,
        )


def _decode_raw(pix: np.ndarray, meta: dict, path: Path):
    """``(cost, unknown)`` of a raw-mode image in grid orientation (nav2's raw rule: ``0..99``
    traversal, ``100`` obstacle, above 100 unknown)."""
    _refuse_trinary_as_raw(pix, path)
    if "cost_min" in meta and "traversal_max" not in meta:
        return _decode_legacy(pix, meta, path)
    try:
        top = int(meta.get("traversal_max", MAX_TRAVERSAL))
        lo = float(meta.get("cost_min", 1.0))
        hi = float(meta.get("cost_max", lo + MAX_TRAVERSAL))
        unknown_cost = float(meta.get("unknown_cost", hi))
    except (TypeError, ValueError):
        raise ValueError(
            f"{path}: fields cost_min, cost_max, unknown_cost must be numbers and traversal_max "
            "an integer"
        ) from None
    if not (0 < top < LETHAL) or not all(math.isfinite(v) for v in (lo, hi, unknown_cost)):
        raise ValueError(f"{path}: need 0 < traversal_max < 100 and finite costs")
    cost = lo + pix.astype(np.float64) / top * (hi - lo)
    unknown = pix > LETHAL
    cost[pix == LETHAL] = np.inf
    cost[unknown] = unknown_cost
    return cost, unknown


def load_costmap(yaml_path) -> Costmap:
    """Read a costmap written by :func:`save_costmap` (or any ROS map-server map).

    ``mode: raw`` images are decoded as nav2 reads them: ``0 .. traversal_max`` (99) traversal
    cost, linear between the YAML's ``cost_min`` and ``cost_max`` (defaults 1 and 100);
    ``100`` lethal; above 100 unknown, with the cost ``unknown_cost`` (default ``cost_max``,
    the most expensive traversal: the risk-averse choice). Files of the old encoding
    (``cost_min`` but no ``traversal_max``: ``0..252`` traversal, ``254`` lethal, ``255``
    unknown) are read as written, with a warning that nav2 misreads them. ``trinary`` and
    ``scale`` maps are decoded with the thresholds: occupied cells are lethal, free cells cost
    1, the rest are unknown and lethal (such a map gives them no cost to plan through at).
    ``negate`` applies to ``trinary`` and ``scale`` only; in ``raw`` mode it is ignored, as
    nav2's map_server ignores it, with a warning. A ``raw`` file whose pixels are only the
    trinary values ``0``, ``205``, ``254`` is refused (a trinary map with the wrong mode, whose
    obstacles would read as the cheapest cells); a ``trinary`` or ``scale`` file that carries
    the raw-mode cost fields this module writes is read as nav2 reads it, with a warning that its
    cheapest cells become obstacles. The result records the mode it was read in.

    As nav2 does, ``mode`` is read in any case (``Raw``) and an alpha channel is ignored in
    ``raw`` mode; in ``scale`` mode a pixel that is not opaque is unknown, and a ``trinary``
    file whose alpha channel changes a cell's class under nav2's rule (which averages the
    opacity into the shade) is refused. In ``trinary`` and ``scale`` mode the thresholds must be
    numbers in ``[0, 1]`` with ``free_thresh < occupied_thresh`` (swapped values are refused);
    ``raw`` mode does not use them and does not check them. A key that is not a
    map_server field but close to one the file lacks (``mdoe: raw``) is refused as a typo;
    other extra keys are ignored, as map_server ignores them.

    Raises:
      ValueError: naming the file and field on a missing, misspelt or malformed field or image
        (a non-zero origin yaw, a colour image, a ``negate`` that is not a boolean, a trinary
        image in ``mode: raw``, swapped thresholds, an alpha channel nav2 would read otherwise
        in a trinary map, a folder or an image given as the YAML).
      FileNotFoundError: when the YAML or the image does not exist.
    """
    path = Path(yaml_path)
    if not path.is_file():
        raise FileNotFoundError(f"costmap YAML not found: {path}")
    meta = read_yaml_mapping(path, "a mapping of map-server fields")
    _refuse_misspelt_fields(meta, path)
    image = path.parent / str(_field(meta, "image", path))
    if not image.is_file():
        raise FileNotFoundError(f"{path}: image file not found: {image}")
    res_field = _field(meta, "resolution", path)
    try:
        res = float(res_field)
    except (TypeError, ValueError):
        raise ValueError(f"{path}: field 'resolution' must be a number: {res_field!r}") from None
    if not (res > 0 and math.isfinite(res)):
        raise ValueError(f"{path}: resolution must be positive, got {res}")
    origin = _origin(meta, path)
    mode = str(meta.get("mode", "trinary")).lower()  # nav2 lowercases it ('Raw' is raw)
    if mode not in ("raw", "trinary", "scale"):
        raise ValueError(f"{path}: field 'mode' must be raw, trinary or scale, got {mode!r}")
    negate = _negate(meta, path)
    if mode != "raw":
        _warn_raw_fields(meta, mode, path)
        free, occ = _thresholds(meta, path)
    pix, alpha = _read_grey(image)
    pix, alpha = pix[::-1], None if alpha is None else alpha[::-1]
    if mode == "raw":
        if negate:
            warnings.warn(
                f"{path}: 'negate' is ignored in raw mode (as nav2's map_server ignores it); "
                "read without it",
                UserWarning,
                stacklevel=2,
            )
        cost, unknown = _decode_raw(pix, meta, path)
    else:
        cost, unknown = _decode_thresholds(pix, alpha, mode, negate, free, occ, image)
    return Costmap(cost, res, origin, unknown, mode=mode)


def _classes(shade: np.ndarray, negate: bool, free: float, occ: float) -> np.ndarray:
    """nav2's threshold rule on ``shade`` in ``[0, 1]``: 0 free, 1 unknown, 2 occupied."""
    p = shade if negate else 1.0 - shade
    return np.where(p > occ, 2, np.where(p < free, 0, 1))


def _decode_thresholds(pix, alpha, mode: str, negate: bool, free: float, occ: float, image):
    """``(cost, unknown)`` of a ``trinary`` / ``scale`` image as nav2's map_server reads it:
    occupied lethal, free cost 1, the rest unknown (lethal). With an alpha channel, ``scale``
    makes every pixel that is not opaque unknown; ``trinary`` averages the opacity into the
    shade (so an opaque 205 reads as free), and a file where that changes any cell's class is
    refused: nav2 and the image would disagree about it."""
    shade = pix.astype(np.float64) / 255.0
    cls = _classes(shade, negate, free, occ)
    if alpha is not None and mode == "scale":
        cls = np.where(alpha == 255, cls, 1)
    elif alpha is not None:
        nav2 = _classes((3.0 * shade + alpha / 255.0) / 4.0, negate, free, occ)
        changed = nav2 != cls
        if changed.any():
            names = ("free", "unknown", "occupied")
            r, c = (int(v) for v in np.argwhere(changed)[0])
            raise ValueError(
                f"{image}: the image has an alpha channel, which nav2's map_server averages into "
                f"a trinary map's shade: {int(changed.sum())} cell(s) would read otherwise than "
                f"they look, e.g. grid cell ({r}, {c}), pixel {int(pix[r, c])} alpha "
                f"{int(alpha[r, c])}: {names[cls[r, c]]} without alpha, {names[nav2[r, c]]} in "
                "nav2; save the map without alpha (a greyscale PGM)"
            )
    cost = np.where(cls == 0, 1.0, np.inf)
    return cost, cls == 1
