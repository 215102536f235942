"""The terrains YAML of a bag run: when the drive was on which terrain (§9.6, 10)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from perception.camera import MapGrid
from rabrl_jax.experiments.pipeline.config import MAX_RANGE
from rabrl_jax.scenarios.loader import check_keys

__all__ = ["BagPlan", "check_poses_on_map", "load_bag_plan"]


@dataclass(frozen=True)
class BagPlan:
    """What the bag's drive did.

    Attributes:
        terrains: Terrain name -> ``[(start_s, end_s), ...]`` intervals of the drive on it.
        reward_demos: ``[(start_s, end_s), ...]`` demonstrations for reward learning.
        grid: The map grid, or None (then the poses' bounding box plus ``max_range``).
        max_range: Projection range (metres).
    """

    terrains: dict[str, list[tuple[float, float]]]
    reward_demos: list[tuple[float, float]]
    grid: MapGrid | None
    max_range: float


def _intervals(value: Any, what: str) -> list[tuple[float, float]]:
    try:
        out = [(float(a), float(b)) for a, b in value]
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a list of [start_s, end_s] intervals") from None
    if not out or any(not (b > a) for a, b in out):
        raise ValueError(f"{what}: every interval needs start < end, got {value!r}")
    return out


FIELDS = ("terrains", "reward_demos", "map", "max_range")
"""The fields of a terrains YAML; any other key is refused (a misspelt ``reward_demos:``
would otherwise silently skip reward learning)."""

MAP_FIELDS = ("resolution", "origin", "size")
"""The fields of its ``map`` entry."""


def load_bag_plan(path: str | Path) -> BagPlan:
    """Read the YAML that tells the bag pipeline what the bag's drive did.

    Format (times in seconds from the first image of the bag)::

        terrains:               # per-terrain demonstrations (at least one interval each)
          road: [[0.0, 4.5]]
          grass: [[5.0, 9.0], [20.0, 22.0]]
          gravel: [[10.0, 14.0]]
        reward_demos:           # optional: demonstrations for reward learning
          - [0.0, 14.0]
        map:                    # optional; default: the poses' bounding box + max_range
          resolution: 0.5
          origin: [-20.0, -20.0]
          size: [80, 80]        # rows, cols
        max_range: 12.0         # optional projection range (metres)

    Raises:
        FileNotFoundError: When the file does not exist.
        ValueError: Naming the malformed field, or an unknown (e.g. misspelt) one with the
            closest known field.
    """
    from rabrl_jax.nav.costmap_files import read_yaml_mapping

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"terrains YAML not found: {p}")
    meta = read_yaml_mapping(p, "a mapping with a 'terrains' entry")
    check_keys(meta, FIELDS, str(p))
    if not isinstance(meta.get("terrains"), dict):
        raise ValueError(f"{p}: needs a 'terrains' mapping of terrain name -> intervals")
    if not meta["terrains"]:
        raise ValueError(f"{p}: 'terrains' is empty")
    terrains = {str(k): _intervals(v, f"{p}: terrains.{k}") for k, v in meta["terrains"].items()}
    _refuse_overlaps(terrains, p)
    demos = [_intervals([d], f"{p}: reward_demos")[0] for d in meta.get("reward_demos", []) or []]
    grid = None
    if meta.get("map") is not None:
        m = meta["map"]
        if isinstance(m, dict):
            check_keys(m, MAP_FIELDS, f"{p}: map")
        try:
            rows, cols = (int(v) for v in m["size"])
            x0, y0 = (float(v) for v in m["origin"])
            grid = MapGrid(rows, cols, float(m["resolution"]), x0, y0)
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(
                f"{p}: map needs resolution, origin [x, y], size [rows, cols] ({e})"
            ) from None
    try:
        max_range = float(meta.get("max_range", MAX_RANGE))
    except (TypeError, ValueError):
        max_range = math.nan
    if not (max_range > 0 and math.isfinite(max_range)):
        raise ValueError(
            f"{p}: max_range must be a positive number of metres, got {meta.get('max_range')!r}"
        )
    return BagPlan(terrains, demos, grid, max_range)


def _refuse_overlaps(terrains: dict[str, list[tuple[float, float]]], p: Path) -> None:
    """Two terrains' intervals that overlap put the frames between on both terrains: their
    evidence then contradicts itself (intervals that only touch are fine)."""
    flat = sorted((a, b, name) for name, ivs in terrains.items() for a, b in ivs)
    for i, (a1, b1, n1) in enumerate(flat):
        for a2, b2, n2 in flat[i + 1 :]:
            if a2 >= b1:
                break
            if n1 != n2:
                raise ValueError(
                    f"{p}: terrains.{n1} [{a1:g}, {b1:g}] and terrains.{n2} [{a2:g}, {b2:g}] "
                    "overlap: the frames of both would be labelled two terrains"
                )


def check_poses_on_map(plan: BagPlan, poses, path) -> None:
    """With a ``map`` in the terrains YAML, every frame's pose must lie on it.

    Raises:
        ValueError: naming the YAML, the map's extent and the poses' (the projection would
            otherwise fail deep inside, naming a pose index only).
    """
    import numpy as np

    if plan.grid is None:
        return
    g = plan.grid
    xy = np.asarray(poses, dtype=float)[:, :2]
    _, _, inside = g.world_to_cell(xy)
    if np.all(inside):
        return
    x1, y1 = g.origin_x + g.cols * g.resolution, g.origin_y + g.rows * g.resolution
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    raise ValueError(
        f"{path}: {int(np.sum(~inside))} of the {len(xy)} frames' poses are off its map "
        f"(x {g.origin_x:g}..{x1:g} m, y {g.origin_y:g}..{y1:g} m); the poses span x "
        f"{lo[0]:.2f}..{hi[0]:.2f} m, y {lo[1]:.2f}..{hi[1]:.2f} m: fix map.origin / map.size, "
        "or drop 'map' to fit the poses"
    )
