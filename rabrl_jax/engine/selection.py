"""Uncertainty and risk-averse weight selection (§5).

All functions work on marginals ``[..., D, K]`` over a value set ``W`` of ``K`` values, so
the same selection serves the exact discrete posterior and histograms of MCMC samples.
"""

from __future__ import annotations

import math

import numpy as np

from rabrl_jax.engine.validation import check_epsilon

DEFAULT_EPSILON = 0.01
"""The project's default acceptable risk of the entropy rule (§5): a feature is flagged as
uncertain when ``H >= 1 - 0.01`` (the village experiment, ``rabrl fit``, ``rabrl query``)."""

ENTROPY_RTOL = 1e-6
"""Relative tolerance of the threshold ``H >= 1 - epsilon`` (§5): a feature counts as
uncertain when ``H >= (1 - epsilon) (1 - ENTROPY_RTOL)``.

The exact posterior is computed in the map's dtype (float32 by default), batched in chunks and
split across devices; the entropy of a marginal that is uniform up to that rounding comes out
as ``1 - 1e-11`` or so, and which side of an exact threshold it lands on would depend on the
chunk size and the device count. ``1 - H`` is quadratic in the deviation from uniform (for
``K = 4``, ``1 - H ~= 1.44 sum_k (p_k - 1/4)^2``), so ``1e-6`` still tells apart any marginal
whose probabilities differ from uniform by more than about ``1e-3``, far above rounding."""


def _check_marginals(marginals) -> np.ndarray:
    p = np.asarray(marginals, dtype=np.float64)
    if p.ndim < 2:
        raise ValueError(f"marginals must have shape [..., D, K], got {p.shape}")
    if p.shape[-1] < 2:
        raise ValueError("marginals need at least 2 values per feature (K >= 2)")
    if not np.all(np.isfinite(p)) or np.any(p < 0):
        raise ValueError("marginals must be finite and non-negative")
    s = p.sum(-1)
    if not np.allclose(s, 1.0, atol=1e-6):
        raise ValueError(f"each marginal must sum to 1 (sums range {s.min():.6g}..{s.max():.6g})")
    return p


def marginals_from_log_prob(log_prob, num_values: int, num_features: int) -> np.ndarray:
    """Marginal of each feature (3.13) from a normalised log-posterior over the product space.

    Args:
      log_prob: ``[..., K**D]`` in ``itertools.product(values, repeat=D)`` order.
      num_values: ``K``.
      num_features: ``D``.

    Returns:
      ``[..., D, K]``: ``P(w_i = W_k | D)``, summed over all other features' values.
    """
    lp = np.asarray(log_prob, dtype=np.float64)
    lead = lp.shape[:-1]
    p = np.exp(lp).reshape(lead + (num_values,) * num_features)
    nl = len(lead)
    out = []
    for i in range(num_features):
        axes = tuple(nl + j for j in range(num_features) if j != i)
        out.append(p.sum(axis=axes))
    return np.stack(out, axis=-2)


def normalized_entropy(marginals) -> np.ndarray:
    """Normalised Shannon entropy (3.14) of each marginal, in ``[0, 1]``.

    .. math:: H(w_i) = -\\sum_k p_k \\log_2 p_k / \\log_2 |W|

    (denominator ``log2 |W|``, not ``log2 |R|``: see §5).

    Args:
      marginals: ``[..., D, K]``.

    Returns:
      ``[..., D]``.
    """
    p = _check_marginals(marginals)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(p > 0, -p * np.log2(np.where(p > 0, p, 1.0)), 0.0)
    h = terms.sum(-1) / math.log2(p.shape[-1])
    return np.clip(h, 0.0, 1.0)


def is_uncertain(entropy, epsilon) -> np.ndarray:
    """The entropy rule's test (§5): which features are uncertain, elementwise.

    .. math:: H(w_i) \\ge (1 - \\epsilon)(1 - \\mathrm{rtol}), \\qquad
        \\mathrm{rtol} = \\text{ENTROPY\\_RTOL} = 10^{-6}

    (see :data:`ENTROPY_RTOL`: the choice does not depend on float rounding).

    Args:
      entropy: normalised entropies (:func:`normalized_entropy`), any shape.
      epsilon: acceptable risk in ``[0, 1]``, broadcasting against ``entropy``.

    Returns:
      bool array of the broadcast shape.
    """
    threshold = (1.0 - np.asarray(epsilon, dtype=np.float64)) * (1.0 - ENTROPY_RTOL)
    return np.asarray(entropy, dtype=np.float64) >= threshold


def select_weights(marginals, values, epsilon, mean=None, floor=None) -> np.ndarray:
    """Risk-averse weights from marginals (§5).

    For each feature ``i``: if ``H(w_i) >= (1 - epsilon)(1 - rtol)`` (flagged, unknown) choose

    ``w_low = min(floor, min_j E[w_j])``,

    else the posterior mean ``E[w_i]`` (default the marginal mean ``sum_k p_k W_k``), with
    ``rtol = ENTROPY_RTOL = 1e-6`` so that the choice does not depend on float rounding (see
    :data:`ENTROPY_RTOL`). ``floor`` defaults to ``min(W)``; taking the minimum with every
    feature's mean guarantees that a flagged feature is never given a higher weight (a lower
    cost) than any certain one. For the exact posterior the means are convex combinations of
    ``W``, so ``w_low = min(W)``; for MCMC samples, whose means can lie below the lowest bin
    *centre*, the floor is the lowest bin *edge* (see :meth:`MCMCResult.risk_floor`).
    ``epsilon = 0`` replaces the marginals that are uniform up to rounding; ``epsilon = 1``
    replaces every feature.

    Args:
      marginals: ``[..., D, K]``.
      values: ``[K]`` the value set ``W`` (or bin centres).
      epsilon: scalar or ``[E]`` acceptable risk in ``[0, 1]``.
      mean: optional ``[..., D]`` posterior means to use for the certain features (e.g. the
        sample mean of MCMC samples); default the marginal mean ``sum_k p_k W_k``.
      floor: optional scalar upper bound on the flagged weight; default ``min(W)``.

    Returns:
      ``[..., D]`` for a scalar ``epsilon``, ``[..., E, D]`` for an array.
    """
    p = _check_marginals(marginals)
    vals = np.asarray(values, dtype=np.float64)
    if vals.shape != (p.shape[-1],):
        raise ValueError(f"values must have shape [K] = [{p.shape[-1]}], got {vals.shape}")
    eps, scalar = check_epsilon(epsilon)
    h = normalized_entropy(p)  # [..., D]
    mean = p @ vals if mean is None else np.asarray(mean, dtype=np.float64)  # [..., D]
    if mean.shape != h.shape:
        raise ValueError(f"mean must have shape {h.shape}, got {mean.shape}")
    floor = vals.min() if floor is None else float(floor)
    if not math.isfinite(floor):
        raise ValueError(f"floor must be finite, got {floor}")
    low = np.minimum(floor, mean.min(-1))  # [...]
    uncertain = is_uncertain(h[..., None, :], eps[:, None])  # [..., E, D]
    out = np.where(uncertain, low[..., None, None], mean[..., None, :])
    return out[..., 0, :] if scalar else out


def risk_averse_weights(posterior, epsilon) -> np.ndarray:
    """Risk-averse weight vector(s) of a posterior (§5); no value iteration is rerun.

    A flagged feature gets ``min(floor, min_j E[w_j])`` (see :func:`select_weights`), so it is
    never cheaper than a certain one.

    Args:
      posterior: anything with ``marginals() -> [..., D, K]``, ``mean() -> [..., D]`` and
        ``values [K]``: a :class:`rabrl_jax.Posterior` (``[D, K]``, or ``[B, D, K]`` for several
        ``beta``; its mean is the marginal mean; floor ``min(W)``) or an MCMC result (histogram
        marginals on its bins, sample mean, floor its :meth:`risk_floor`, the lowest bin edge).
      epsilon: scalar or ``[E]`` in ``[0, 1]``.

    Returns:
      ``[D]``, ``[E, D]``, ``[B, D]`` or ``[B, E, D]``.
    """
    if not all(hasattr(posterior, a) for a in ("marginals", "mean", "values")):
        raise TypeError(
            "posterior must be a rabrl_jax.Posterior or an MCMC result (marginals(), mean(), "
            f"values), got {type(posterior).__name__}; for marginals [D, K] use "
            "select_weights(marginals, values, epsilon)"
        )
    floor_fn = getattr(posterior, "risk_floor", None)
    floor = floor_fn() if callable(floor_fn) else None
    return select_weights(
        posterior.marginals(), posterior.values, epsilon, posterior.mean(), floor=floor
    )
