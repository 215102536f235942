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

from rabrl_jax.engine.validation import integral_cells

__all__ = [
    "Costmap",
    "check_mask",
    "costmap",
    "costmaps",
    "unobserved",
]


def unobserved(mdp) -> np.ndarray:
    """``[H, W]`` bool: passable cells whose feature vector is all zeros (never observed).

    In the perception pipeline a cell no camera saw keeps zero features; its reward ``w . 0 = 0``
    would otherwise make it look like neutral (often the cheapest) terrain (§7).
    """
    return np.asarray(mdp.passable_np, bool) & ~np.any(mdp.features_np != 0, axis=-1)


def check_mask(mask, shape, name: str) -> np.ndarray:
    """A bool ``[H, W]`` mask, checked against the map's ``shape``.

    Raises:
      ValueError: naming ``name`` on a mask of another shape or of another dtype than bool.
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
    return costmaps(
        mdp,
        w[None],
        c_min=c_min,
        reference=reference,
        unknown=unknown,
        unknown_reward=unknown_reward,
    )[0]


def costmaps(
    mdp,
    weights,
    *,
    c_min: float = 1.0,
    reference: float | None = None,
    unknown=None,
    unknown_reward: float | None = None,
    cells=None,
) -> np.ndarray:
    """The costmaps of ``K`` weight vectors at once (§7): :func:`costmap` of each row.

    .. math:: \\mathrm{cost}_k(s) = \\max(R_{ref,k} - r_k(s), 0) + c_{min},
              \\quad r_k(s) = w_k \\cdot \\phi(s) \\text{ (known) or } r_{u,k}
              \\text{ (unknown)}

    Args:
      mdp: a :class:`rabrl_jax.GridMDP`.
      weights: ``[K, D]`` weight vectors.
      c_min: the cost of the best cell, ``> 0``.
      reference: one ``R_ref`` shared by all vectors; ``None`` gives each vector its own, the
        largest reward it gives a passable cell (as :func:`costmap`).
      unknown: ``[H, W]`` bool mask of cells never observed, or ``None``.
      unknown_reward: ``r_u`` for every vector; ``None`` is ``min(w_k)`` for vector ``k``.
      cells: optional ``[N]`` flat cell indices (``row * W + col``): return the costs at these
        cells only (no ``[K, H, W]`` array is built, except for ``reference=None``).

    Returns:
      ``[K, H, W]`` float64 costs (``[K, N]`` with ``cells``), ``inf`` on obstacles.

    Raises:
      ValueError: as :func:`costmap`, for weights of shape other than ``[K, D]``, or ``cells``
        that are not integral flat indices of the map.
    """
    w = np.asarray(weights, dtype=np.float64)
    D = mdp.num_features
    if w.ndim != 2 or w.shape[1] != D or w.shape[0] < 1:
        raise ValueError(f"weights must have shape [K, D] = [K, {D}], got {list(w.shape)}")
    if not np.all(np.isfinite(w)):
        raise ValueError("weights contain NaN or inf")
    if not (float(c_min) > 0 and math.isfinite(float(c_min))):
        raise ValueError(f"c_min must be positive, got {c_min!r}")
    pas = mdp.passable_np.ravel()
    mask = None
    if unknown is not None:
        mask = check_mask(unknown, mdp.shape, "unknown").ravel()
        ru = w.min(axis=1) if unknown_reward is None else np.full(w.shape[0], float(unknown_reward))
        if not np.all(np.isfinite(ru)):
            raise ValueError(f"unknown_reward must be finite, got {unknown_reward!r}")
    if reference is not None:
        ref = float(reference)
        if not math.isfinite(ref):
            raise ValueError(f"reference must be finite, got {reference!r}")
    phi = mdp.features_np.reshape(-1, D)

    def rewards(ids):  # [K, N]
        r = w @ phi[ids].T
        return r if mask is None else np.where(mask[ids], ru[:, None], r)

    if reference is None:
        ref = rewards(np.nonzero(pas)[0]).max(axis=1, keepdims=True)  # [K, 1]
    ids = np.arange(pas.size) if cells is None else _flat_cells(cells, pas.size)
    cost = np.where(pas[ids], np.maximum(ref - rewards(ids), 0.0) + float(c_min), np.inf)
    return cost.reshape(w.shape[0], *mdp.shape) if cells is None else cost


def _flat_cells(cells, size: int) -> np.ndarray:
    """``cells`` of :func:`costmaps` as int64 flat indices, checked: integral (a ``1.5`` was
    truncated) and in ``0 .. size - 1`` (a ``-1`` read the last cell, a ``size`` raised an
    IndexError)."""
    try:
        ids = integral_cells(np.ravel(cells), "cells")
    except ValueError:
        raise ValueError(
            f"cells must be integer flat indices row * W + col, got {cells!r}"
        ) from None
    bad = (ids < 0) | (ids >= size)
    if bad.any():
        raise ValueError(
            f"cells must be flat indices row * W + col in 0..{size - 1}, got "
            f"{int(ids[np.argmax(bad)])}"
        )
    return ids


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
