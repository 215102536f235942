"""Costmaps from learned weights, and their files in the ROS map-server / nav2 convention (SPEC 7).

A costmap turns the reward map ``R_w(s) = w . phi(s)`` (3.4) into a positive traversal cost

.. math:: \\mathrm{cost}(s) = \\max(R_{ref} - R_w(s), 0) + c_{min},

a second layer beside the obstacle layer: impassable cells are lethal (``inf``).

Files: an 8-bit image (PGM or PNG) plus a YAML file as read by the ROS ``map_server`` / nav2
``map_server``::

    image: village_costmap.pgm
    mode: raw              # pixel values are cost values, as below
    resolution: 0.5        # metres per cell
    origin: [0.0, 0.0, 0.0]  # x, y, yaw of the LOWER-LEFT pixel
    negate: 0
    occupied_thresh: 0.65
    free_thresh: 0.196
    cost_min: 1.0          # extra keys (ignored by ROS): the float cost of pixel value 0
    cost_max: 4.0          # ... and of pixel value 252

Pixel values follow ``costmap_2d``: ``0 .. 252`` traversal cost (linear between ``cost_min``
and ``cost_max``), ``253`` inscribed, ``254`` lethal, ``255`` unknown. Image row 0 is the top
of the map (highest ``y``), so image rows are flipped relative to the grid, whose row 0 is at
the origin.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import yaml

from rabrl_jax.nav.files import read_yaml_mapping

__all__ = [
    "Costmap",
    "costmap",
    "save_costmap",
    "load_costmap",
    "LETHAL",
    "INSCRIBED",
    "UNKNOWN",
    "MAX_TRAVERSAL",
]

MAX_TRAVERSAL = 252
"""Largest pixel value of a traversable cell."""
INSCRIBED = 253
LETHAL = 254
UNKNOWN = 255


def costmap(mdp, weights, *, c_min: float = 1.0, reference: float | None = None) -> np.ndarray:
    """Positive traversal cost of every cell from a weight vector (SPEC 7, (3.4)).

    .. math:: \\mathrm{cost}(s) = \\max(R_{ref} - w \\cdot \\phi(s), 0) + c_{min}

    Args:
      mdp: a :class:`rabrl_jax.GridMDP` (its features ``[H, W, D]`` and passable mask are used).
      weights: ``[D]`` weight vector.
      c_min: the cost of the best cell, ``> 0``.
      reference: ``R_ref``; ``None`` uses the largest reward on a passable cell of this map.
        Pass ``max(W)`` to make costmaps of different maps and weight vectors comparable.

    Returns:
      ``[H, W]`` float64 costs, ``>= c_min`` on passable cells and ``inf`` on obstacles.

    Raises:
      ValueError: on a weight vector of the wrong shape or non-finite values, or ``c_min <= 0``.
    """
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (mdp.num_features,):
        raise ValueError(f"weights must have shape [D] = [{mdp.num_features}], got {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError("weights contain NaN or inf")
    if not (float(c_min) > 0 and math.isfinite(float(c_min))):
        raise ValueError(f"c_min must be positive, got {c_min!r}")
    r = mdp.features_np @ w
    pas = mdp.passable_np
    ref = float(r[pas].max()) if reference is None else float(reference)
    if not math.isfinite(ref):
        raise ValueError(f"reference must be finite, got {reference!r}")
    cost = np.maximum(ref - r, 0.0) + float(c_min)
    return np.where(pas, cost, np.inf)


@dataclasses.dataclass(frozen=True, eq=False)
class Costmap:
    """A costmap read from disk.

    Attributes:
      cost: ``[H, W]`` float64: traversal cost, ``inf`` lethal (and inscribed), NaN unknown.
      resolution: metres per cell.
      origin: ``(x, y)`` of the lower-left corner of cell ``(0, 0)``.
    """

    cost: np.ndarray
    resolution: float
    origin: tuple[float, float]

    @property
    def passable(self) -> np.ndarray:
        """``[H, W]`` bool: finite cost."""
        return np.isfinite(self.cost)

    @property
    def shape(self) -> tuple[int, int]:
        return self.cost.shape


def _encode(cost: np.ndarray, passable: np.ndarray):
    trav = passable & np.isfinite(cost)
    unknown = passable & np.isnan(cost)
    vals = cost[trav]
    lo = float(vals.min()) if vals.size else 0.0
    hi = float(vals.max()) if vals.size else 1.0
    if hi <= lo:
        hi = lo + 1.0
    img = np.full(cost.shape, LETHAL, np.uint8)
    scaled = np.rint((cost[trav] - lo) / (hi - lo) * MAX_TRAVERSAL)
    img[trav] = np.clip(scaled, 0, MAX_TRAVERSAL).astype(np.uint8)
    img[unknown] = UNKNOWN
    return img, lo, hi


def save_costmap(
    path_stem,
    cost,
    passable=None,
    resolution: float = 1.0,
    origin=(0.0, 0.0),
    *,
    image_format: str = "pgm",
) -> Path:
    """Write a costmap as ``<path_stem>.pgm`` (or ``.png``) plus ``<path_stem>.yaml`` (SPEC 7).

    Args:
      path_stem: file path without extension; folders are created.
      cost: ``[H, W]`` costs; ``inf`` is lethal, NaN unknown.
      passable: optional ``[H, W]`` bool; impassable cells are lethal.
      resolution: metres per cell.
      origin: ``(x, y)`` of the lower-left corner of cell ``(0, 0)`` (the lower-left pixel).
      image_format: ``"pgm"`` or ``"png"``.

    Returns:
      The YAML path.

    Raises:
      ValueError: on bad shapes, a non-positive resolution or an unknown image format.
    """
    from PIL import Image

    c = np.asarray(cost, dtype=np.float64)
    if c.ndim != 2:
        raise ValueError(f"cost must have shape [H, W], got {c.shape}")
    pas = np.ones(c.shape, bool) if passable is None else np.asarray(passable, bool)
    if pas.shape != c.shape:
        raise ValueError(f"passable must have shape {c.shape} like cost, got {pas.shape}")
    pas = pas & ~np.isposinf(c)
    if not (float(resolution) > 0 and math.isfinite(float(resolution))):
        raise ValueError(f"resolution must be positive, got {resolution!r}")
    fmt = image_format.lower().lstrip(".")
    if fmt not in ("pgm", "png"):
        raise ValueError(f"image_format must be 'pgm' or 'png', got {image_format!r}")
    stem = Path(path_stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    img, lo, hi = _encode(c, pas)
    image_path = stem.with_name(stem.name + "." + fmt)
    Image.fromarray(img[::-1].copy(), mode="L").save(image_path)
    x0, y0 = (float(v) for v in origin)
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
    }
    yaml_path = stem.with_name(stem.name + ".yaml")
    yaml_path.write_text(yaml.safe_dump(meta, sort_keys=False))
    return yaml_path


def _field(meta: dict, key: str, path: Path):
    if key not in meta:
        raise ValueError(f"{path}: missing field '{key}'")
    return meta[key]


def load_costmap(yaml_path) -> Costmap:
    """Read a costmap written by :func:`save_costmap` (or any ROS map-server map).

    ``mode: raw`` images are decoded as cost values (``0 .. 252`` traversal, linear between the
    YAML's ``cost_min`` and ``cost_max``, defaults 1 and 253; ``253``/``254`` lethal; ``255``
    unknown). ``trinary`` and ``scale`` maps are decoded with the thresholds: occupied cells
    are lethal, free cells cost 1, the rest unknown.

    Raises:
      ValueError: naming the file and field on a missing or malformed field or image.
      FileNotFoundError: when the YAML or the image does not exist.
    """
    from PIL import Image

    path = Path(yaml_path)
    if not path.is_file():
        raise FileNotFoundError(f"costmap YAML not found: {path}")
    meta = read_yaml_mapping(path, "a mapping of map-server fields")
    image = path.parent / str(_field(meta, "image", path))
    if not image.is_file():
        raise FileNotFoundError(f"{path}: image file not found: {image}")
    res_field, origin_field = _field(meta, "resolution", path), _field(meta, "origin", path)
    try:
        res = float(res_field)
        origin = [float(v) for v in origin_field]
    except (TypeError, ValueError):
        raise ValueError(f"{path}: resolution must be a number and origin [x, y, yaw]") from None
    if not (res > 0 and math.isfinite(res)):
        raise ValueError(f"{path}: resolution must be positive, got {res}")
    if len(origin) not in (2, 3):
        raise ValueError(f"{path}: origin must be [x, y, yaw], got {origin}")
    mode = str(meta.get("mode", "trinary"))
    negate = int(meta.get("negate", 0))
    try:
        pix = np.asarray(Image.open(image).convert("L"), dtype=np.uint8)[::-1]
    except OSError as e:
        raise ValueError(f"{image}: cannot read image ({e})") from None
    if mode == "raw":
        lo = float(meta.get("cost_min", 1.0))
        hi = float(meta.get("cost_max", lo + MAX_TRAVERSAL))
        cost = lo + pix.astype(np.float64) / MAX_TRAVERSAL * (hi - lo)
        cost[pix >= INSCRIBED] = np.inf
        cost[pix == UNKNOWN] = np.nan
    elif mode in ("trinary", "scale"):
        occ = float(_field(meta, "occupied_thresh", path))
        free = float(_field(meta, "free_thresh", path))
        p = pix.astype(np.float64) / 255.0
        if not negate:
            p = 1.0 - p
        cost = np.full(pix.shape, np.nan)
        cost[p < free] = 1.0
        cost[p > occ] = np.inf
    else:
        raise ValueError(f"{path}: field 'mode' must be raw, trinary or scale, got {mode!r}")
    return Costmap(cost, res, (origin[0], origin[1]))
