"""The cost of a path under a posterior over weight vectors, and its risk (§11.1).

For a path ``xi`` and a weight vector ``w`` the path's cost is

.. math:: C_w(\\xi) = \\sum_{\\text{moves } (s \\to s')} \\ell(s \\to s')\\, \\mathrm{cost}_w(s'),

with ``l = 1`` for straight and ``sqrt(2)`` for diagonal moves and ``cost_w`` the costmap of
``w`` (§7, :func:`rabrl_jax.nav.costmap.costmaps`, one shared reference ``R_ref``). Under a
posterior restricted to its support ``w_1 .. w_K`` with probabilities ``p_k``, ``C`` is a
discrete random variable; this module gives its exact ``CVaR_alpha`` and quantiles.

The cost model writes every support vector's per-cell cost as ``coef [K, m] . basis(s)``: a
path's ``K`` costs are then ``coef`` times the sum of its moves' basis rows, which is also how
the linear programs of :mod:`rabrl_jax.nav.cvar_planner` see them.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from rabrl_jax.engine.validation import integral_cells, path_array
from rabrl_jax.nav.costmap import check_mask, costmaps

__all__ = [
    "MOVE_COSTS",
    "CostModel",
    "basis_sum",
    "check_alpha",
    "check_c_min",
    "check_path",
    "cost_model",
    "cvar",
    "discrete_quantile",
    "move_basis",
    "path_costs",
    "support_reference",
    "unknown_cells",
]

MOVE_COSTS = ("entered", "mean")
"""``"entered"``: a move costs ``l * cost(cell entered)`` (§11.1); ``"mean"``:
``l * (cost(from) + cost(to)) / 2``, the convention of :func:`rabrl_jax.plan` and
:func:`rabrl_jax.path_cost`."""

_MAX_DENSE = 50_000_000  # largest K * m the cost rows may have


def cvar(values, prob, alpha: float) -> float:
    """Exact ``CVaR_alpha`` of a discrete distribution: the mean of its worst ``alpha`` mass.

    .. math:: \\mathrm{CVaR}_\\alpha = \\frac{1}{\\alpha} \\sum_k p'_k c_k, \\qquad
        p'_k = \\min(p_k, \\max(\\alpha - \\textstyle\\sum_{c_j > c_k \\text{ first}} p_j, 0))

    with the values sorted from worst (largest) to best. ``alpha = 1`` is the mean,
    ``alpha -> 0`` the largest value with positive probability.

    Args:
      values: ``[K]`` costs.
      prob: ``[K]`` probabilities (normalised here).
      alpha: in ``(0, 1]``.
    """
    a = check_alpha(alpha)
    c = np.asarray(values, np.float64).ravel()
    p = np.asarray(prob, np.float64).ravel()
    if c.shape != p.shape or c.size == 0:
        raise ValueError(f"values and prob must have the same shape [K], got {c.shape}, {p.shape}")
    if np.any(p < 0) or not np.isfinite(p.sum()) or p.sum() <= 0:
        raise ValueError("prob must be non-negative with a positive sum")
    p = p / p.sum()
    order = np.argsort(-c, kind="stable")
    c, p = c[order], p[order]
    before = np.concatenate([[0.0], np.cumsum(p)[:-1]])
    take = np.clip(np.minimum(p, a - before), 0.0, None)
    return float(np.sum(take * c) / a)


def discrete_quantile(values, prob, q: float) -> float:
    """The ``q``-quantile of a discrete distribution: the smallest value ``c`` with
    ``P(C <= c) >= q``.

    Args:
      values: ``[K]`` values.
      prob: ``[K]`` probabilities (normalised here).
      q: in ``[0, 1]``.
    """
    c = np.asarray(values, np.float64).ravel()
    p = np.asarray(prob, np.float64).ravel()
    order = np.argsort(c, kind="stable")
    cdf = np.cumsum(p[order]) / p.sum()
    i = int(np.searchsorted(cdf, float(q) - 1e-12, side="left"))
    return float(c[order][min(i, c.size - 1)])


def check_alpha(alpha) -> float:
    """``alpha`` as a float, after checking it is a CVaR level in ``(0, 1]``."""
    a = float(alpha)
    if not (0.0 < a <= 1.0):
        raise ValueError(f"alpha must be in (0, 1], got {alpha!r}")
    return a


def check_c_min(c_min) -> float:
    """``c_min`` as a float, after checking it is positive and finite."""
    c = float(c_min)
    if not (c > 0 and math.isfinite(c)):
        raise ValueError(f"c_min must be positive, got {c_min!r}")
    return c


def unknown_cells(mdp, unknown) -> np.ndarray | None:
    """The passable cells of an ``[H, W]`` bool mask of unobserved cells, or ``None`` when
    there are none (or ``unknown`` is ``None``).

    Raises:
      ValueError: on a mask of the wrong shape or dtype.
    """
    if unknown is None:
        return None
    u = check_mask(unknown, mdp.shape, "unknown") & mdp.passable_np
    return u if u.any() else None


def support_reference(mdp, weights, unknown=None) -> float:
    """``max_k max_s w_k . phi(s)`` over passable cells (not ``unknown`` ones): the smallest
    ``R_ref`` for which every support vector's costmap is linear in ``w`` (no clipping in
    §7's ``max(., 0)``)."""
    known = mdp.passable_np if unknown is None else mdp.passable_np & ~unknown
    if not known.any():
        known = mdp.passable_np
    phi = np.unique(mdp.features_np[known], axis=0)  # [U, D]
    w = np.asarray(weights, np.float64)
    best = -np.inf
    for i in range(0, w.shape[0], 512):
        best = max(best, float((phi @ w[i : i + 512].T).max()))
    return best


@dataclasses.dataclass(frozen=True, eq=False)
class CostModel:
    """Per-cell costs of ``K`` weight vectors as ``cost_k(s) = coef[k] . basis(s)`` (§7).

    Attributes:
      linear: the basis is ``[1, phi(s)]`` (plus an unknown-cell indicator); else one
        indicator per distinct feature vector (``types``).
      features: ``[H*W, D]`` the map's features.
      types: ``[H*W]`` distinct-feature-vector index of each cell (``-1`` off the passable
        cells; unknown cells share the last index), or ``None`` for the linear basis.
      coef: ``[K, m]`` coefficients.
      unknown: ``[H*W]`` bool, the cells priced by the last column of the linear basis, or
        ``None``.
    """

    linear: bool
    features: np.ndarray
    types: np.ndarray | None
    coef: np.ndarray
    unknown: np.ndarray | None = None

    @property
    def m(self) -> int:
        """The number of basis functions."""
        return self.coef.shape[1]


def cost_model(
    mdp, weights, *, c_min: float, reference: float, unknown=None, unknown_reward=None
) -> CostModel:
    """The cost model of ``weights [K, D]`` on ``mdp``: the costmaps of §7, as coefficients.

    The coefficients are values of :func:`rabrl_jax.nav.costmap.costmaps` (one shared
    ``R_ref = reference``). When no costmap clips (``reference`` at least
    :func:`support_reference`), the costmap of ``w_k`` is affine in the features on the known
    cells, ``cost_k(s) = (R_ref + c_min) - w_k . phi(s)``, and the basis is ``[1, phi(s)]``
    (``m = D + 1``); otherwise it is an indicator of the cell's distinct feature vector, with
    that feature vector's costs as coefficients. Unknown cells (``unknown``, §7: no terrain
    evidence) get one more indicator column holding the costmaps' cost of an unknown cell.

    Args:
      mdp: the grid.
      weights: ``[K, D]``.
      c_min, reference: the costmaps' ``c_min`` and ``R_ref``.
      unknown: ``[H, W]`` bool passable cells never observed (:func:`unknown_cells`), or
        ``None``.
      unknown_reward: their reward, as in :func:`rabrl_jax.costmap`.

    Raises:
      ValueError: when the costmaps clip and ``K`` times the number of distinct feature vectors
        is too large for the indicator basis.
    """
    phi = mdp.features_np.reshape(-1, mdp.num_features)
    pas = mdp.passable_np.ravel()
    w = np.asarray(weights, np.float64)
    K, D = w.shape
    unk = None if unknown is None else unknown.ravel()
    known = pas if unk is None else pas & ~unk

    def costs_at(ids):  # [K, len(ids)]: the costmaps at these flat cells
        return costmaps(
            mdp,
            w,
            c_min=c_min,
            reference=reference,
            unknown=unknown,
            unknown_reward=unknown_reward,
            cells=ids,
        )

    extra = np.zeros((K, 0)) if unk is None else costs_at(np.nonzero(unk)[0][:1])  # [K, 1]
    linear = support_reference(mdp, w, unknown) <= reference + 1e-12
    uniq, first, inv = np.unique(phi[known], axis=0, return_index=True, return_inverse=True)
    U = uniq.shape[0]
    if linear and D + 1 <= U:
        coef = np.concatenate([np.full((K, 1), reference + c_min), -w, extra], axis=1)
        return CostModel(True, phi, None, coef, unk)
    if K * U > _MAX_DENSE:
        raise ValueError(
            f"the costmaps clip at reference {reference:g} and the map has {U} distinct feature "
            f"vectors: {K} x {U} cost coefficients is too many; pass reference >= "
            f"{support_reference(mdp, w, unknown):g} (costs linear in w) or use fewer support "
            "vectors"
        )
    known_ids = np.nonzero(known)[0]
    types = np.full(phi.shape[0], -1, np.int64)
    types[known_ids] = inv.ravel()
    if unk is not None:
        types[unk] = U
    coef = np.concatenate([costs_at(known_ids[first]), extra], axis=1)
    return CostModel(False, phi, types, coef, None)


def _cell_basis(model: CostModel, cells, scale):
    """Sparse ``[n, m]``: ``scale[i] * basis(cells[i])``."""
    import scipy.sparse as sp

    n = cells.size
    if model.linear:
        dense = np.concatenate([np.ones((n, 1)), model.features[cells]], axis=1)
        if model.unknown is not None:
            u = model.unknown[cells]
            dense = np.concatenate([np.where(u[:, None], 0.0, dense), u[:, None] * 1.0], axis=1)
        return sp.csr_matrix(scale[:, None] * dense)
    return sp.csr_matrix((scale, (np.arange(n), model.types[cells])), shape=(n, model.m))


def move_basis(model: CostModel, tail, head, length, move_cost: str):
    """Sparse ``[E, m]``: each move's cost basis, ``C_k = coef[k] . sum_e x_e row_e``.

    Args:
      model: the cost model.
      tail, head: ``[E]`` flat cell ids of the moves' ends.
      length: ``[E]`` the moves' lengths ``l``.
      move_cost: one of :data:`MOVE_COSTS`.
    """
    if move_cost == "entered":
        return _cell_basis(model, head, length)
    return _cell_basis(model, tail, 0.5 * length) + _cell_basis(model, head, 0.5 * length)


def basis_sum(model: CostModel, tail, head, length, move_cost: str) -> np.ndarray:
    """``[m]``: the basis summed over the moves ``tail -> head`` (a path's ``y``)."""
    return np.asarray(move_basis(model, tail, head, length, move_cost).sum(0)).ravel()


def path_costs(
    mdp,
    weights,
    path,
    *,
    c_min: float = 1.0,
    reference: float | None = None,
    move_cost: str = "entered",
    unknown=None,
    unknown_reward: float | None = None,
) -> np.ndarray:
    """``[K]`` costs ``C_{w_k}(xi)`` of one path under each weight vector (§11.1).

    Args:
      mdp: the grid (features, passable, connectivity).
      weights: ``[K, D]`` (or ``[D]``).
      path: ``[T, 2]`` cells, each step a move of the grid.
      c_min, reference: the costmap of §7 (``reference=None``:
        :func:`support_reference` of ``weights``).
      move_cost: one of :data:`MOVE_COSTS`.
      unknown, unknown_reward: cells perception never observed and their reward, as in
        :func:`rabrl_jax.costmap` (§7).

    Raises:
      ValueError: on a path that leaves the map, enters an obstacle, jumps or has a
        non-integral cell.
    """
    w = np.atleast_2d(np.asarray(weights, np.float64))
    if w.shape[1] != mdp.num_features or not np.all(np.isfinite(w)):
        raise ValueError(f"weights must be finite with shape [K, {mdp.num_features}]")
    if move_cost not in MOVE_COSTS:
        raise ValueError(f"move_cost must be one of {MOVE_COSTS}, got {move_cost!r}")
    unk = unknown_cells(mdp, unknown)
    ref = support_reference(mdp, w, unk) if reference is None else float(reference)
    p = check_path(mdp, path)
    H, W = mdp.shape
    ids = p[:, 0] * W + p[:, 1]
    steps = np.diff(p, axis=0)
    length = np.hypot(steps[:, 0], steps[:, 1])
    model = cost_model(
        mdp, w, c_min=check_c_min(c_min), reference=ref, unknown=unk, unknown_reward=unknown_reward
    )
    return model.coef @ basis_sum(model, ids[:-1], ids[1:], length, move_cost)


def check_path(mdp, path) -> np.ndarray:
    """``[T, 2]`` int64 cells of a path, after checking every cell is integral, on the map and
    passable, and every step a move of the grid.

    Raises:
      ValueError: naming the first bad cell or step.
    """
    p = path_array(path)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 1:
        raise ValueError(f"path must have shape [T, 2], got {p.shape}")
    p = integral_cells(p, "path cells")
    H, W = mdp.shape
    off = (p[:, 0] < 0) | (p[:, 0] >= H) | (p[:, 1] < 0) | (p[:, 1] >= W)
    if off.any():
        t = int(np.argmax(off))
        raise ValueError(f"path cell {t} {tuple(p[t].tolist())} is off the {H}x{W} map")
    blocked = ~mdp.passable_np[p[:, 0], p[:, 1]]
    if blocked.any():
        t = int(np.argmax(blocked))
        raise ValueError(f"path cell {t} {tuple(p[t].tolist())} is on an obstacle")
    offs = set(mdp.offsets)
    for t, st in enumerate(np.diff(p, axis=0)):
        if (int(st[0]), int(st[1])) not in offs:
            raise ValueError(
                f"path step {t} from {tuple(p[t].tolist())} to {tuple(p[t + 1].tolist())} "
                f"is not a move of this {mdp.connectivity}-connected grid"
            )
    return p
