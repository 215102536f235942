"""``log sum exp`` on the host (numpy), without importing ``scipy.special``.

Importing ``scipy.special`` costs 0.3-0.6 s (its array-API layer imports much of numpy's
optional modules), more than a warm ``rabrl fit`` spends solving. :func:`logsumexp` computes
what ``scipy.special.logsumexp(a, axis, keepdims=...)`` does for real arrays, with the same
operations in the same order (the largest element factored out and counted, the others summed
through ``log1p``), so the results are the same numbers.
"""

from __future__ import annotations

import numpy as np

__all__ = ["logsumexp"]


def logsumexp(a, axis=None, keepdims: bool = False):
    """``log(sum(exp(a), axis))``, stable for large and ``-inf`` entries.

    ``max + log(m) + log1p(sum_{a_i < max} exp(a_i - max) / m)`` with ``m`` the number of
    entries equal to the maximum; where that is not finite (an ``inf`` or ``nan`` maximum),
    ``log(sum(exp(a)))``. An empty reduction is ``-inf``.

    Args:
      a: real array (integers are taken as float64).
      axis: an axis, a tuple of axes, or ``None`` (all).
      keepdims: keep the reduced axes with length 1.

    Returns:
      The reduced array (a numpy scalar when 0-d).
    """
    a = np.asarray(a)
    if not np.issubdtype(a.dtype, np.floating):
        a = a.astype(np.float64)
    a = np.atleast_1d(a)
    axis = tuple(range(a.ndim)) if axis is None else axis
    if a.size == 0:
        shape = np.asarray(a.shape)
        shape[np.asarray(axis)] = 1
        out = np.full(tuple(shape), -np.inf, dtype=a.dtype)
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            out = _factored(a, axis)
        finite = np.isfinite(out)
        if not finite.all():  # an inf or nan maximum: the plain sum, only then
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                out_inf = np.log(np.sum(np.exp(a), axis=axis, keepdims=True))
            out = np.where(finite, out, out_inf)
    out = np.squeeze(out, axis=axis) if not keepdims else out
    return out[()] if out.ndim == 0 else out


def _factored(a: np.ndarray, axis) -> np.ndarray:
    """The maximum factored out, kept dims (scipy's ``_logsumexp`` without weights)."""
    a_max = np.max(a, axis=axis, keepdims=True)
    is_max = a == a_max
    rest = a.copy()
    rest[is_max] = -np.inf
    m = np.sum(is_max.astype(a.dtype), axis=axis, keepdims=True, dtype=a.dtype)
    e = np.exp(rest - a_max)
    s = np.sum(e, axis=axis, keepdims=True, dtype=e.dtype)
    s = np.where(s == 0, s, s / m)
    sgn = np.sign(s + 1) * np.sign(m)
    s = np.where(s < -1, -s - 2, s)
    m = np.abs(m)
    out = np.log1p(s) + np.log(m) + a_max
    out[sgn < 0] = np.nan
    return out
