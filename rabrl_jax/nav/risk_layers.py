"""Risk layers for any costmap planner: each cell's CVaR and the entropy of its cost (§11.1).

A planner such as nav2's NavFn, Smac or Theta* plans on one costmap, not on a distribution.
Two layers give it the posterior anyway, per cell, from the cost model of the CVaR planner
(:mod:`rabrl_jax.nav.path_risk`: the costmaps of §7 with one shared reference ``R_ref``,
unobserved cells at ``unknown_reward``). For the support ``w_1 .. w_K`` (probabilities
``p_k``) and a cell ``s`` with costs ``c_k(s) = cost_{w_k}(s)``:

- :func:`cvar_costmap`: ``CVaR_alpha[c(s)]``, the mean of the worst ``alpha`` mass of the
  cell's cost. CVaR is subadditive and positively homogeneous, so for any path ``xi``

  .. math:: \\mathrm{CVaR}_\\alpha\\Big[\\sum_e \\ell_e\\, c(s_e)\\Big]
      \\le \\sum_e \\ell_e\\, \\mathrm{CVaR}_\\alpha[c(s_e)]:

  a shortest path on the CVaR layer minimises an upper bound of the path's CVaR (a
  conservative costmap; equality when the cells' costs are comonotone, e.g. one terrain).
- :func:`uncertainty_costmap`: the entropy of the cell's cost, normalised to ``[0, 1]`` (0:
  the posterior is sure of the cell's cost; 1: the cost is uniform over the values the
  support gives it).

:func:`save_risk_layers` writes both beside a costmap in the nav2 raw encoding of
:mod:`rabrl_jax.nav.costmap_files` (``0..99`` cost, ``100`` lethal, ``255`` unknown).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from rabrl_jax.engine.support import DEFAULT_MASS_TOL, Support, as_support
from rabrl_jax.nav.costmap import Costmap, check_mask, costmaps
from rabrl_jax.nav.path_risk import check_alpha, check_c_min, support_reference, unknown_cells

__all__ = [
    "CVAR_STEM",
    "DEFAULT_ALPHA",
    "UNCERTAINTY_STEM",
    "cell_cvar",
    "cell_entropy",
    "cvar_costmap",
    "save_risk_layers",
    "uncertainty_costmap",
]

DEFAULT_ALPHA = 0.1
"""The CVaR level the CLI writes the CVaR layer at (as :func:`rabrl_jax.cvar_plan`'s default)."""
CVAR_STEM = "costmap_cvar"
"""File stem of the CVaR layer (``costmap_cvar.{pgm,yaml}``)."""
UNCERTAINTY_STEM = "costmap_uncertainty"
"""File stem of the uncertainty layer (``costmap_uncertainty.{pgm,yaml}``)."""

_CHUNK = 4_000_000  # largest K x (cells) block of costs held at once
_REL_TOL = 1e-9  # costs closer than this (relative) are one value of the cell's cost


def _support(mdp, posterior, mass_tol, bins=None) -> Support:
    """The posterior's support, checked against the map (before any work on the map)."""
    lp = getattr(posterior, "log_prob", None)
    if lp is not None and not isinstance(posterior, Support) and np.ndim(lp) != 1:
        raise ValueError(
            f"the posterior has several betas (log_prob shape {list(np.shape(lp))}): the risk "
            "layers need a posterior fitted with one beta"
        )
    sup = as_support(posterior, mass_tol=mass_tol)
    D = mdp.num_features
    if sup.weights.ndim != 2 or sup.weights.shape[1] != D:
        raise ValueError(
            f"the posterior has weight vectors of shape {list(sup.weights.shape)}, but the map "
            f"has D = {D} features: expected [K, {D}]"
        )
    if bins is None:
        return sup
    b = np.asarray(bins, np.float64).ravel()
    if b.size < 2 or not np.all(np.isfinite(b)) or np.any(np.diff(b) <= 0):
        raise ValueError(f"bins must be >= 2 strictly increasing finite centres, got {b}")
    mids = 0.5 * (b[1:] + b[:-1])  # on an edge: the upper bin
    snapped = b[np.searchsorted(mids, sup.weights, side="right")]
    return Support.from_probabilities(*_merge(snapped, sup.prob))


def _merge(weights, prob):
    """Equal weight vectors merged, their probabilities added."""
    uniq, inv = np.unique(weights, axis=0, return_inverse=True)
    return uniq, np.bincount(inv.ravel(), weights=prob, minlength=uniq.shape[0])


def _cell_types(mdp, unk):
    """``(first [U], inverse [H*W])``: one representative passable cell per distinct
    (feature vector, unobserved) pair, and each cell's pair index (``-1`` off passable cells).
    Cells of one pair have the same cost under every weight vector."""
    pas = mdp.passable_np.ravel()
    phi = mdp.features_np.reshape(pas.size, -1)
    u = np.zeros(pas.size) if unk is None else unk.ravel().astype(np.float64)
    ids = np.nonzero(pas)[0]
    _, first, inv = np.unique(
        np.concatenate([phi[ids], u[ids, None]], axis=1),
        axis=0,
        return_index=True,
        return_inverse=True,
    )
    types = np.full(pas.size, -1, np.int64)
    types[ids] = inv.ravel()
    return ids[first], types


def _layer(mdp, per_type, *, unknown, c_min, reference, unknown_reward, sup):
    """The ``[H, W]`` layer ``per_type(costs [K, n], prob [K]) -> [n]`` of the support's
    cell costs (:func:`rabrl_jax.nav.costmap.costmaps` at one cell per distinct type), with
    the checked ``unknown`` mask (``[H, W]`` bool)."""
    cm = check_c_min(c_min)
    unk_mask = (
        np.zeros(mdp.shape, bool) if unknown is None else check_mask(unknown, mdp.shape, "unknown")
    )
    unk = unknown_cells(mdp, unk_mask)
    ref = support_reference(mdp, sup.weights, unk) if reference is None else float(reference)
    if not math.isfinite(ref):
        raise ValueError(f"reference must be finite, got {reference!r}")
    first, types = _cell_types(mdp, unk)
    vals = np.empty(first.size)
    step = max(1, _CHUNK // sup.size)
    for i in range(0, first.size, step):
        c = costmaps(
            mdp,
            sup.weights,
            c_min=cm,
            reference=ref,
            unknown=unk,
            unknown_reward=unknown_reward,
            cells=first[i : i + step],
        )  # [K, n]
        vals[i : i + step] = per_type(c, sup.prob)
    out = np.where(types >= 0, vals[np.maximum(types, 0)], np.inf).reshape(mdp.shape)
    return out, unk_mask & mdp.passable_np


def cell_cvar(costs, prob, alpha: float) -> np.ndarray:
    """``[n]``: the exact ``CVaR_alpha`` of each column of ``costs [K, n]`` under ``prob [K]``.

    .. math:: \\mathrm{CVaR}_\\alpha = \\frac{1}{\\alpha} \\sum_k p'_k c_{(k)}, \\qquad
        p'_k = \\min\\big(p_{(k)}, \\max(\\alpha - \\textstyle\\sum_{j < k} p_{(j)}, 0)\\big)

    with each column's costs sorted from the largest, ``c_(1) >= c_(2) >= ...`` (the columns
    of :func:`rabrl_jax.nav.path_risk.cvar`).
    """
    c = np.asarray(costs, np.float64)
    p = np.asarray(prob, np.float64)
    order = np.argsort(-c, axis=0, kind="stable")
    cs = np.take_along_axis(c, order, axis=0)
    ps = p[order]
    before = np.cumsum(ps, axis=0) - ps
    take = np.clip(np.minimum(ps, alpha - before), 0.0, None)
    return np.sum(take * cs, axis=0) / alpha


def cell_entropy(costs, prob) -> np.ndarray:
    """``[n]``: the normalised entropy of each column of ``costs [K, n]`` under ``prob [K]``.

    .. math:: H(s) = \\frac{-\\sum_v q_v \\log q_v}{\\log n_s}, \\qquad
        q_v = \\sum_{k:\\ c_k(s) = v} p_k

    over the ``n_s`` distinct values ``v`` of the column (values within a relative ``1e-9``
    are one); ``H = 0`` when ``n_s = 1``.
    """
    c = np.asarray(costs, np.float64)
    p = np.asarray(prob, np.float64)
    K, n = c.shape
    order = np.argsort(c, axis=0, kind="stable")
    cs = np.take_along_axis(c, order, axis=0)
    ps = p[order]
    new = np.diff(cs, axis=0) > _REL_TOL * (1.0 + np.abs(cs[1:]))  # [K-1, n]
    gid = np.concatenate([np.zeros((1, n), np.int64), np.cumsum(new, axis=0)], axis=0)
    q = np.bincount((gid + K * np.arange(n)).T.ravel(), weights=ps.T.ravel(), minlength=K * n)
    q = q.reshape(n, K)
    h = -np.sum(np.where(q > 0, q * np.log(np.where(q > 0, q, 1.0)), 0.0), axis=1)
    ns = gid[-1] + 1
    return np.where(ns > 1, h / np.log(np.maximum(ns, 2)), 0.0).clip(0.0, 1.0)


def cvar_costmap(
    mdp,
    posterior,
    *,
    alpha: float,
    unknown=None,
    c_min: float = 1.0,
    reference: float | None = None,
    unknown_reward: float | None = None,
    mass_tol: float = DEFAULT_MASS_TOL,
) -> Costmap:
    """Each cell's ``CVaR_alpha`` of its traversal cost under the posterior (§11.1).

    .. math:: \\mathrm{cvar}(s) = \\mathrm{CVaR}_\\alpha[c_w(s)], \\quad w \\sim
        \\text{support}(p), \\quad c_w(s) = \\max(R_{ref} - r_w(s), 0) + c_{min}

    with the costmaps of §7 (:func:`rabrl_jax.costmaps`) under the cost model of
    :func:`rabrl_jax.cvar_plan` and :func:`rabrl_jax.monitor_plan`: one shared ``R_ref``
    (default :func:`rabrl_jax.nav.path_risk.support_reference`, the largest reward any support
    vector gives a passable observed cell) and unobserved cells at ``unknown_reward`` (default
    ``min(w_k)`` per vector). For any path of moves ``e`` (lengths ``l_e``) entering cells
    ``s_e``, ``sum_e l_e cvar(s_e) >= CVaR_alpha[C_w(path)]`` (subadditivity): a planner on
    this layer minimises an upper bound of the path's CVaR.

    Args:
      mdp: the grid (:class:`rabrl_jax.GridMDP`, features ``[H, W, D]``).
      posterior: a :class:`rabrl_jax.Posterior` fitted with one beta, an MCMC result, a
        :class:`rabrl_jax.Support` or a ``(weights [K, D], prob [K])`` pair.
      alpha: CVaR level in ``(0, 1]`` (1: the posterior mean cost; smaller: more risk-averse).
      unknown: optional ``[H, W]`` bool mask of cells perception never observed (e.g.
        :func:`rabrl_jax.unobserved`).
      c_min: the costmaps' ``c_min > 0``.
      reference: the costmaps' shared ``R_ref`` (``None``: see above).
      unknown_reward: the reward of ``unknown`` cells (``None``: ``min(w_k)`` per vector).
      mass_tol: posterior mass that may be left out of the support.

    Returns:
      :class:`rabrl_jax.Costmap`: ``cost [H, W]`` the cell CVaRs (``inf`` on obstacles,
      ``>= c_min`` elsewhere), the map's resolution and origin, ``unknown`` the passable
      ``unknown`` cells.

    Raises:
      ValueError: before any work, on ``alpha`` outside ``(0, 1]``, a posterior with several
        betas or weight vectors of another ``D``, a mask of the wrong shape or dtype, or bad
        ``c_min`` / ``reference``.
    """
    a = check_alpha(alpha)
    sup = _support(mdp, posterior, mass_tol)
    cost, unk = _layer(
        mdp, lambda c, p: cell_cvar(c, p, a), unknown=unknown, c_min=c_min,
        reference=reference, unknown_reward=unknown_reward, sup=sup,
    )  # fmt: skip
    return Costmap(cost, float(mdp.resolution), tuple(mdp.origin), unk, mode="raw")


def uncertainty_costmap(
    mdp,
    posterior,
    *,
    unknown=None,
    bins=None,
    c_min: float = 1.0,
    reference: float | None = None,
    unknown_reward: float | None = None,
    mass_tol: float = DEFAULT_MASS_TOL,
) -> Costmap:
    """The posterior entropy of each cell's traversal cost, normalised to ``[0, 1]``.

    With the cell costs ``c_k(s)`` of :func:`cvar_costmap`'s cost model and ``q_v`` the
    posterior mass of each of the ``n_s`` distinct values ``v`` the support gives the cell,

    .. math:: u(s) = \\frac{-\\sum_v q_v \\log q_v}{\\log n_s} \\in [0, 1]
        \\quad (u(s) = 0 \\text{ when } n_s = 1):

    0 when the posterior is sure of the cell's cost, 1 when the cost is uniform over the values
    it can take. On a cell of one terrain ``i`` (one-hot features), ``c_k(s) = R_ref + c_min -
    w_{k,i}`` is one-to-one in ``w_i``, and ``u(s)`` is the normalised marginal entropy
    ``H(w_i)`` of (3.14) whenever the support holds all ``|W|`` values of ``w_i``. Written to
    a file, ``u`` is the pixel ``round(99 u)``.

    Args:
      mdp, posterior, unknown, c_min, reference, unknown_reward, mass_tol: as
        :func:`cvar_costmap`.
      bins: optional ``[V]`` increasing bin centres: each support vector's weights are first
        moved to the nearest centre (an edge goes to the upper bin, as the MCMC histograms of
        §5) and equal vectors merged. Pass the MCMC bins for a sampled posterior: its samples
        are all distinct, and without bins every cell's cost would look uniform.

    Returns:
      :class:`rabrl_jax.Costmap` whose ``cost [H, W]`` is ``u`` (``inf`` on obstacles).

    Raises:
      ValueError: as :func:`cvar_costmap` (no ``alpha``), and on bad ``bins``.
    """
    sup = _support(mdp, posterior, mass_tol, bins)
    ent, unk = _layer(
        mdp, cell_entropy, unknown=unknown, c_min=c_min, reference=reference,
        unknown_reward=unknown_reward, sup=sup,
    )  # fmt: skip
    return Costmap(ent, float(mdp.resolution), tuple(mdp.origin), unk, mode="raw")


def save_risk_layers(
    out_dir,
    mdp,
    posterior,
    *,
    alpha: float = DEFAULT_ALPHA,
    unknown=None,
    bins=None,
    image_format: str = "pgm",
    mass_tol: float = DEFAULT_MASS_TOL,
) -> tuple[Path, Path]:
    """Write the CVaR and uncertainty layers as nav2 map-server files into ``out_dir``.

    ``costmap_cvar.{pgm,yaml}``: :func:`cvar_costmap` at ``alpha``, encoded as
    :func:`rabrl_jax.save_costmap` encodes a costmap (``0..99`` linear between the smallest
    and largest traversal CVaR, ``100`` lethal, ``255`` unknown).
    ``costmap_uncertainty.{pgm,yaml}``: :func:`uncertainty_costmap`, pixel ``round(99 u)``
    (``cost_min: 0``, ``cost_max: 1`` in the YAML), ``100`` lethal, ``255`` unknown.

    Args:
      out_dir: the folder (created).
      mdp, posterior, alpha, unknown, mass_tol: as :func:`cvar_costmap`.
      bins: as :func:`uncertainty_costmap`.
      image_format: ``"pgm"`` or ``"png"``.

    Returns:
      ``(cvar YAML path, uncertainty YAML path)``.
    """
    from rabrl_jax.nav.costmap_files import save_costmap

    a = check_alpha(alpha)
    cv = cvar_costmap(mdp, posterior, alpha=a, unknown=unknown, mass_tol=mass_tol)
    un = uncertainty_costmap(mdp, posterior, unknown=unknown, bins=bins, mass_tol=mass_tol)
    out = Path(out_dir)
    common = dict(resolution=cv.resolution, origin=cv.origin, image_format=image_format)
    y_cvar = save_costmap(out / CVAR_STEM, cv.cost, unknown=cv.unknown, **common)
    y_unc = save_costmap(
        out / UNCERTAINTY_STEM, un.cost, unknown=un.unknown, value_range=(0.0, 1.0), **common
    )
    return y_cvar, y_unc
