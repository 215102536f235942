"""A planner-agnostic plan monitor (§11.3).

Given any path (cells, or poses in metres) and a posterior (exact or MCMC), report for every
pose its terrain, whether perception observed it, and the marginal entropy (3.14) of its
features; flag the poses on features the entropy rule (§5) calls uncertain
(``H(w_i) >= 1 - epsilon``); and give the posterior distribution of the path's cost
``C_w(xi)`` of §11.1: mean, an equal-tailed credible interval and ``CVaR_alpha``. A path
that enters flagged terrain is reported before it is executed.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from rabrl_jax.engine.selection import DEFAULT_EPSILON, is_uncertain
from rabrl_jax.engine.support import DEFAULT_MASS_TOL, as_support
from rabrl_jax.engine.validation import path_array
from rabrl_jax.nav.costmap import check_mask
from rabrl_jax.nav.path_risk import cvar, discrete_quantile, path_costs, support_reference

__all__ = ["PlanReport", "monitor_plan"]


@dataclasses.dataclass(frozen=True, eq=False)
class PlanReport:
    """What :func:`monitor_plan` found.

    Attributes:
      cells: ``[T, 2]`` the path's cells.
      terrain: ``[T]`` index of each pose's dominant feature (``-1``: no terrain).
      entropy: ``[T]`` largest marginal entropy among the features present at each pose.
      flagged: indices of the poses on an uncertain feature.
      unobserved: indices of the poses on cells perception never saw (empty without
        ``unknown``).
      uncertain_features: indices of the features the entropy rule calls uncertain.
      feature_entropy: ``[D]`` the posterior's marginal entropies.
      cost_mean: ``E[C]``.
      cost_cvar: ``CVaR_alpha[C]``.
      cost_interval: ``(lo, hi)``, the equal-tailed ``interval`` credible interval of ``C``.
      costs: ``[K, 2]`` per support vector: the path's cost and its probability.
      alpha: the CVaR level.
      epsilon: the entropy rule's acceptable risk.
      length_m: the path length in metres.
      summary: a plain-text report.
    """

    cells: np.ndarray
    terrain: np.ndarray
    entropy: np.ndarray
    flagged: np.ndarray
    unobserved: np.ndarray
    uncertain_features: np.ndarray
    feature_entropy: np.ndarray
    cost_mean: float
    cost_cvar: float
    cost_interval: tuple[float, float]
    costs: np.ndarray
    alpha: float
    epsilon: float
    length_m: float
    summary: str

    @property
    def ok(self) -> bool:
        """No pose on uncertain terrain and none unobserved."""
        return self.flagged.size == 0 and self.unobserved.size == 0


def _runs(idx: np.ndarray) -> str:
    """``[3, 4, 5, 9]`` -> ``"3-5, 9"``."""
    if idx.size == 0:
        return "none"
    parts, start, prev = [], int(idx[0]), int(idx[0])
    for i in idx[1:]:
        i = int(i)
        if i != prev + 1:
            parts.append(f"{start}-{prev}" if prev > start else f"{start}")
            start = i
        prev = i
    parts.append(f"{start}-{prev}" if prev > start else f"{start}")
    return ", ".join(parts)


def monitor_plan(
    mdp,
    posterior,
    path,
    *,
    epsilon: float = DEFAULT_EPSILON,
    alpha: float = 0.1,
    unknown=None,
    units: str = "cells",
    threshold: float = 0.5,
    interval: float = 0.9,
    c_min: float = 1.0,
    reference: float | None = None,
    feature_names=None,
    mass_tol: float = DEFAULT_MASS_TOL,
    unknown_reward: float | None = None,
) -> PlanReport:
    """Check a path against the posterior before it is executed (§11.3).

    Args:
      mdp: the grid (features ``[H, W, D]``, passable, resolution, origin).
      posterior: a :class:`rabrl_jax.Posterior` (one beta) or an MCMC result (anything with
        ``entropy() [D]`` and ``support()``, :class:`rabrl_jax.Support`).
      path: ``[T, 2]`` cells ``(row, col)`` (or a :class:`rabrl_jax.Demonstration`), or with
        ``units="metres"`` poses ``[T, 2+]`` ``(x, y[, yaw])`` converted with the map's
        resolution and origin (repeats dropped, gaps filled along a straight line, §1).
      epsilon: the entropy rule's acceptable risk (§5): feature ``i`` is uncertain when
        ``H(w_i) >= 1 - epsilon`` (:func:`rabrl_jax.engine.selection.is_uncertain`); default
        :data:`rabrl_jax.engine.selection.DEFAULT_EPSILON` (0.01).
      alpha: the CVaR level of the cost report, in ``(0, 1]``.
      unknown: optional ``[H, W]`` bool mask of cells perception never observed (e.g.
        :func:`rabrl_jax.unobserved`), as in :func:`rabrl_jax.cvar_plan` and
        :func:`rabrl_jax.costmap`: the poses on them are reported, and their cost uses
        ``unknown_reward`` (default ``min(w_k)`` per support vector; §7).
      units: ``"cells"`` or ``"metres"``.
      threshold: a pose is on feature ``i`` when ``phi_i >= threshold``; in ``(0, max phi]``.
      interval: credible mass of ``cost_interval``, in ``(0, 1)``.
      c_min, reference: the costmaps of §7 (``reference=None``: the largest reward any
        support vector gives a passable cell).
      feature_names: optional ``D`` names for the summary.
      mass_tol: posterior mass that may be left out of the cost distribution.
      unknown_reward: the reward of unobserved cells (see ``unknown``).

    Returns:
      :class:`PlanReport`.

    Raises:
      ValueError: on a path off the map, on an obstacle or with jumps, bad parameters, or an
        ``unknown`` mask of the wrong shape or dtype.
    """
    eps, a, ci, names = _check_report_args(mdp, epsilon, alpha, interval, feature_names)
    threshold = _check_threshold(mdp, threshold)
    D = mdp.num_features
    cells = _path_cells(mdp, path, units)
    sup = as_support(posterior, mass_tol=mass_tol)
    if sup.weights.shape[1] != D:
        raise ValueError(f"the posterior has {sup.weights.shape[1]} features but the map has {D}")
    if unknown is not None:
        unknown = check_mask(unknown, mdp.shape, "unknown")
    ref = support_reference(mdp, sup.weights, unknown) if reference is None else float(reference)
    costs = path_costs(
        mdp,
        sup.weights,
        cells,
        c_min=c_min,
        reference=ref,
        unknown=unknown,
        unknown_reward=unknown_reward,
    )  # validates the path
    cells = np.asarray(cells).astype(np.int64)
    h = _posterior_entropy(posterior, D)
    uncertain = np.nonzero(is_uncertain(h, eps))[0]  # the entropy rule's own test (§5)
    phi = mdp.features_np[cells[:, 0], cells[:, 1]]  # [T, D]
    on = phi >= float(threshold)
    terrain = np.where(phi.max(1) > 0, np.argmax(phi, axis=1), -1)
    ent = np.where(on, h[None], 0.0).max(1, initial=0.0)
    flagged = np.nonzero(on[:, uncertain].any(1))[0] if uncertain.size else np.array([], int)
    unobserved = np.array([], int)
    if unknown is not None:
        unobserved = np.nonzero(unknown[cells[:, 0], cells[:, 1]])[0]
    p = sup.prob
    mean = float(p @ costs)
    cv = cvar(costs, p, a)
    lo = discrete_quantile(costs, p, 0.5 - ci / 2)
    hi = discrete_quantile(costs, p, 0.5 + ci / 2)
    steps = np.diff(cells, axis=0)
    length = float(np.hypot(steps[:, 0], steps[:, 1]).sum() * mdp.resolution)
    text = _summary(
        cells, length, p.size, mean, (lo, hi), ci, a, cv, eps, names, h, uncertain, on, flagged,
        unobserved if unknown is not None else None,
    )  # fmt: skip
    return PlanReport(
        cells=cells,
        terrain=terrain,
        entropy=ent,
        flagged=flagged,
        unobserved=unobserved,
        uncertain_features=uncertain,
        feature_entropy=h,
        cost_mean=mean,
        cost_cvar=cv,
        cost_interval=(lo, hi),
        costs=np.stack([costs, p], axis=1),
        alpha=a,
        epsilon=eps,
        length_m=length,
        summary=text,
    )


def _check_report_args(mdp, epsilon, alpha, interval, feature_names):
    """Checks :func:`monitor_plan`'s scalar arguments.

    Returns:
      ``(epsilon, alpha, interval, names [D])``.
    """
    from rabrl_jax.engine.validation import check_epsilon

    eps = float(check_epsilon(epsilon)[0][0])
    a = float(alpha)
    if not (0.0 < a <= 1.0):
        raise ValueError(f"alpha must be in (0, 1], got {alpha!r}")
    ci = float(interval)
    if not (0.0 < ci < 1.0):
        raise ValueError(f"interval must be in (0, 1), got {interval!r}")
    D = mdp.num_features
    if isinstance(feature_names, str):  # "abc" was read as the names a, b, c
        raise ValueError(
            f"feature_names must be a list of {D} names, got the string {feature_names!r}"
        )
    names = [f"feature {i}" for i in range(D)] if feature_names is None else list(feature_names)
    if len(names) != D:
        raise ValueError(f"feature_names must have {D} names, got {len(names)}")
    return eps, a, ci, names


def _check_threshold(mdp, threshold) -> float:
    """The ``threshold`` of "a pose is on feature ``i``" (``phi_i >= threshold``), checked: a
    NaN, one at or below 0 (every pose on every feature, zeros included) or one above every
    feature value of the map (no pose on any) would make the flags meaningless, silently."""
    t = float(threshold)
    top = float(mdp.features_np[mdp.passable_np].max())
    if not (math.isfinite(t) and t > 0):
        raise ValueError(
            f"threshold must be a number > 0 (a pose is on feature i when phi_i >= threshold), "
            f"got {threshold!r}"
        )
    if t > top:
        raise ValueError(
            f"threshold {t:g} is above every feature value of the map (at most {top:g}): no "
            "pose would be on any feature, and none flagged"
        )
    return t


def _path_cells(mdp, path, units):
    """The path as cells ``[T, 2]``: as given (``"cells"``) or from poses (``"metres"``, §1)."""
    from rabrl_jax.engine.demonstrations import Demonstration

    if units == "metres":
        xy = np.asarray(path, np.float64)
        return Demonstration.from_poses(
            xy,
            resolution=mdp.resolution,
            origin=mdp.origin,
            shape=mdp.shape,
            connectivity=mdp.connectivity,
        ).cells
    if units == "cells":
        return path_array(path)
    raise ValueError(f"units must be 'cells' or 'metres', got {units!r}")


def _posterior_entropy(posterior, D):
    """The posterior's normalised marginal entropies ``[D]`` (§5), checked."""
    if not hasattr(posterior, "entropy"):
        raise TypeError("posterior must have entropy() (a Posterior or an MCMC result)")
    h = np.asarray(posterior.entropy(), np.float64)
    if h.shape != (D,):
        raise ValueError(f"the posterior's entropy has shape {h.shape}, expected [{D}]")
    return h


def _summary(
    cells, length, K, mean, interval, ci, a, cv, eps, names, h, uncertain, on, flagged, unobserved
):
    """The report's text: path, cost distribution, uncertain features, flags, verdict.

    ``unobserved`` is ``None`` when no ``unknown`` mask was given (no line for it).
    """
    lo, hi = interval
    lines = [
        f"path: {len(cells)} cells, {length:.2f} m, from {tuple(cells[0].tolist())} to "
        f"{tuple(cells[-1].tolist())}",
        f"cost under the posterior ({K} weight vectors): mean {mean:.2f}, "
        f"{ci:.0%} interval [{lo:.2f}, {hi:.2f}], CVaR_{a:g} {cv:.2f}",
        "uncertain features (H >= 1 - epsilon = "
        f"{1 - eps:g}): "
        + (
            ", ".join(f"{names[i]} (H {h[i]:.3f})" for i in uncertain) if uncertain.size else "none"
        ),
    ]
    if flagged.size:
        feats = sorted({names[i] for i in uncertain if on[flagged][:, i].any()})
        lines.append(f"flagged: {flagged.size} cells on {', '.join(feats)}: {_runs(flagged)}")
    else:
        lines.append("flagged: none")
    n_unobserved = 0
    if unobserved is not None:
        n_unobserved = unobserved.size
        lines.append(
            f"unobserved: {unobserved.size} cells"
            + (f": {_runs(unobserved)}" if unobserved.size else "")
        )
    verdict = "OK" if flagged.size == 0 and n_unobserved == 0 else "WARNING"
    reasons = []
    if flagged.size:
        reasons.append("enters terrain the posterior is uncertain about")
    if n_unobserved:
        reasons.append("crosses cells perception never observed")
    lines.append(f"verdict: {verdict}" + (f": the path {' and '.join(reasons)}" if reasons else ""))
    return "\n".join(lines)
