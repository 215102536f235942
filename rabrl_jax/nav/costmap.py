"""Costmaps from learned weights (§7).

A costmap turns the reward map ``R_w(s) = w . phi(s)`` (3.4) into a positive traversal cost

.. math:: \\mathrm{cost}(s) = \\max(R_{ref} - R_w(s), 0) + c_{min},

a second layer beside the obstacle layer: impassable cells are lethal (``inf``). Cells that
perception never observed (:func:`unobserved`) carry no terrain evidence: they are unknown, and
their cost is the risk-averse one, that of the reward ``min(W)`` (§7).

Their files (PGM/PNG + map-server YAML) are read and written by
:mod:`rabrl_jax.nav.costmap_files`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

__all__ = [
    "Costmap",
    "costmap",
    "unobserved",
]


def unobserved(mdp) -> np.ndarray:
    """``[H, W]`` bool: passable cells whose feature vector is all zeros (never observed).

    In the perception pipeline a cell no camera saw keeps zero features; its reward ``w . 0 = 0``
    would otherwise make it look like neutral (often the cheapest) terrain (§7).
    """
    return np.asarray(mdp.passable_np, bool) & ~np.any(mdp.features_np != 0, axis=-1)


def check_mask(mask, shape, name: str) -> np.ndarray:
    """``mask`` as an ``[H, W]`` bool array of ``shape``.

    Raises:
      ValueError: naming ``name`` when the shape or dtype differ.
    """
    m = np.asarray(mask)
    if m.shape != tuple(shape):
        raise ValueError(
            f"{name} must be an [H, W] = {list(shape)} mask, got shape {list(m.shape)}"
        )
    if m.dtype != bool:
        raise ValueError(f"{name} must be a bool mask, got dtype {m.dtype}")
    return m


def costmap(
    mdp,
    weights,
    *,
    c_min: float = 1.0,
    reference: float | None = None,
    unknown=None,
    unknown_reward: float | None = None,
) -> np.ndarray:
    """Positive traversal cost of every cell from a weight vector (§7, (3.4)).

    .. math:: \\mathrm{cost}(s) = \\max(R_{ref} - r(s), 0) + c_{min},
              \\quad r(s) = w \\cdot \\phi(s) \\text{ (known) or } r_u \\text{ (unknown)}

    Args:
      mdp: a :class:`rabrl_jax.GridMDP` (its features ``[H, W, D]`` and passable mask are used).
      weights: ``[D]`` weight vector.
      c_min: the cost of the best cell, ``> 0``.
      reference: ``R_ref``; ``None`` uses the largest reward on a passable cell of this map.
        Pass ``max(W)`` to make costmaps of different maps and weight vectors comparable.
      unknown: ``[H, W]`` bool mask of cells perception never observed (e.g.
        :func:`unobserved`), or ``None`` (none). Their reward is ``unknown_reward`` instead of
        their features' reward.
      unknown_reward: ``r_u``; ``None`` is ``min(weights)``. Pass ``min(W)``, the risk-averse
        value of a feature without evidence (§5).

    Returns:
      ``[H, W]`` float64 costs, ``>= c_min`` on passable cells and ``inf`` on obstacles.

    Raises:
      ValueError: on a weight vector of the wrong shape or non-finite values, ``c_min <= 0``, a
        mask of the wrong shape or dtype, or a non-finite ``unknown_reward`` or ``reference``.
    """
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (mdp.num_features,):
        raise ValueError(f"weights must have shape [D] = [{mdp.num_features}], got {list(w.shape)}")
    if not np.all(np.isfinite(w)):
        raise ValueError("weights contain NaN or inf")
    if not (float(c_min) > 0 and math.isfinite(float(c_min))):
        raise ValueError(f"c_min must be positive, got {c_min!r}")
    r = mdp.features_np @ w
    pas = mdp.passable_np
    if unknown is not None:
        mask = check_mask(unknown, pas.shape, "unknown")
        ru = float(w.min()) if unknown_reward is None else float(unknown_reward)
        if not math.isfinite(ru):
            raise ValueError(f"unknown_reward must be finite, got {unknown_reward!r}")
        r = np.where(mask, ru, r)
    ref = float(r[pas].max()) if reference is None else float(reference)
    if not math.isfinite(ref):
        raise ValueError(f"reference must be finite, got {reference!r}")
    cost = np.maximum(ref - r, 0.0) + float(c_min)
    return np.where(pas, cost, np.inf)


@dataclasses.dataclass(frozen=True, eq=False)
class Costmap:
    """A costmap read from disk.

    Attributes:
      cost: ``[H, W]`` float64: traversal cost, ``inf`` lethal; unknown cells hold the
        file's ``unknown_cost`` (the risk-averse cost; ``cost_max`` when the file has none).
      resolution: metres per cell.
      origin: ``(x, y)`` of the lower-left corner of cell ``(0, 0)``.
      unknown: ``[H, W]`` bool: cells marked unknown in the file.
      mode: the map_server mode the file was read in (``raw``, ``trinary`` or ``scale``).
    """

    cost: np.ndarray
    resolution: float
    origin: tuple[float, float]
    unknown: np.ndarray = None
    mode: str = "raw"

    def __post_init__(self):
        if self.unknown is None:
            object.__setattr__(self, "unknown", np.zeros(np.shape(self.cost), bool))

    @property
    def passable(self) -> np.ndarray:
        """``[H, W]`` bool: finite cost (unknown cells included)."""
        return np.isfinite(self.cost)

    @property
    def shape(self) -> tuple[int, int]:
        return self.cost.shape
