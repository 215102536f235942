"""Evaluation metrics for planned paths (§7): risk (3.15), path length, Welch tests, and the
modified Hausdorff distance (4.13)."""

from __future__ import annotations

import dataclasses
import math
import numbers
import warnings

import numpy as np

from rabrl_jax.engine.validation import check_resolution, path_array

__all__ = ["risk", "path_length", "welch_test", "WelchResult", "modified_hausdorff"]


def _cells(cells, name: str = "path") -> np.ndarray:
    p = path_array(cells)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 1:
        raise ValueError(f"{name} must have shape [T, 2] with T >= 1, got {p.shape}")
    if not np.issubdtype(p.dtype, np.integer):
        if not np.all(np.isfinite(p)) or not np.all(p == np.round(p)):
            raise ValueError(f"{name} cells must be integer (row, col) indices")
    return p.astype(np.int64)


def risk(cells, features, feature: int, *, threshold: float | None = None) -> float:
    """Risk (3.15): the fraction of a trajectory's states on the dangerous feature.

    Args:
      cells: ``[T, 2]`` path cells (row, col).
      features: ``[H, W, D]`` features of the map the risk is judged on (the true map), or
        a :class:`rabrl_jax.GridMDP` (its features).
      feature: index of the dangerous feature.
      threshold: ``None`` averages the feature value over the states (for one-hot features
        this is the fraction of states on it); a number counts the states whose feature value
        is ``>= threshold``.

    Returns:
      Risk in ``[0, 1]`` for features in ``[0, 1]``.

    Raises:
      ValueError: on bad shapes, a feature index out of range, or a cell off the map.
    """
    p = _cells(cells)
    f = np.asarray(getattr(features, "features_np", features), dtype=np.float64)
    if f.ndim != 3:
        raise ValueError(f"features must have shape [H, W, D], got {f.shape}")
    if isinstance(feature, bool | np.bool_) or not isinstance(feature, numbers.Integral):
        # 2.7 was read as feature 2, True as 1, 'mud' raised int()'s error
        raise ValueError(
            f"feature must be an integer index in 0..{f.shape[-1] - 1}, got {feature!r}"
        )
    if not (0 <= int(feature) < f.shape[-1]):
        raise ValueError(f"feature index {feature} out of range for D = {f.shape[-1]}")
    if threshold is not None and not math.isfinite(float(threshold)):
        raise ValueError(f"threshold must be a finite number or None, got {threshold!r}")
    H, W = f.shape[:2]
    if np.any((p[:, 0] < 0) | (p[:, 0] >= H) | (p[:, 1] < 0) | (p[:, 1] >= W)):
        raise ValueError(f"path leaves the {H}x{W} map")
    v = f[p[:, 0], p[:, 1], int(feature)]
    if threshold is not None:
        v = (v >= float(threshold)).astype(np.float64)
    return float(v.mean())


def path_length(cells, resolution: float = 1.0) -> float:
    """Path length in metres: ``resolution * sum_t ||s_{t+1} - s_t||`` (``sqrt(2)`` per
    diagonal step).

    Args:
      cells: ``[T, 2]`` path cells.
      resolution: metres per cell.
    """
    p = _cells(cells)
    res = check_resolution(resolution)
    d = np.sqrt(np.sum(np.diff(p, axis=0).astype(np.float64) ** 2, axis=1))
    return float(d.sum() * res)


@dataclasses.dataclass(frozen=True)
class WelchResult:
    """A two-sided Welch two-means test.

    Attributes:
      statistic: the t statistic (``nan`` when undefined, ``+-inf`` for distinct constant
        samples).
      pvalue: two-sided p-value (1.0 for identical constant samples, 0.0 for distinct constant
        samples).
      mean_a: mean of the first sample.
      mean_b: mean of the second sample.
    """

    statistic: float
    pvalue: float
    mean_a: float
    mean_b: float


def welch_test(a, b) -> WelchResult:
    """Two-sided Welch test of equal means (§7), ``scipy.stats.ttest_ind(equal_var=False)``.

    Zero-variance cases are decided explicitly instead of returning NaN: when both samples are
    constant, identical means give ``p = 1`` and different means ``p = 0`` (no variability
    at all can explain the difference). When only one is constant the Welch statistic is
    well defined and scipy is used.

    Args:
      a: ``[n]`` sample, ``n >= 2``.
      b: ``[m]`` sample, ``m >= 2``.

    Raises:
      ValueError: on a sample with fewer than 2 finite values.
    """
    from scipy import stats

    x = np.asarray(a, dtype=np.float64).ravel()
    y = np.asarray(b, dtype=np.float64).ravel()
    for name, s in (("a", x), ("b", y)):
        if s.size < 2:
            raise ValueError(f"Welch test: sample {name} needs at least 2 values, got {s.size}")
        if not np.all(np.isfinite(s)):
            raise ValueError(f"Welch test: sample {name} contains NaN or inf")
    ma, mb = float(x.mean()), float(y.mean())
    va, vb = float(x.var(ddof=1)), float(y.var(ddof=1))
    scale = max(abs(ma), abs(mb), 1.0)
    if va <= (1e-12 * scale) ** 2 and vb <= (1e-12 * scale) ** 2:
        if math.isclose(ma, mb, rel_tol=1e-12, abs_tol=1e-12):
            return WelchResult(float("nan"), 1.0, ma, mb)
        return WelchResult(math.copysign(math.inf, ma - mb), 0.0, ma, mb)
    with warnings.catch_warnings():  # scipy warns about precision when one sample is constant
        warnings.simplefilter("ignore", RuntimeWarning)
        res = stats.ttest_ind(x, y, equal_var=False)
    return WelchResult(float(res.statistic), float(res.pvalue), ma, mb)


def modified_hausdorff(expert, autonomous, resolution: float = 1.0) -> float:
    """Modified Hausdorff distance (4.13) from an expert trajectory ``A`` to an autonomous one
    ``B``: ``mean_{a in A} min_{b in B} ||a - b||``, in metres.

    Args:
      expert: ``[T_A, 2]`` cells (or positions).
      autonomous: ``[T_B, 2]`` cells (or positions).
      resolution: metres per cell (1 for positions already in metres).
    """
    a = path_array(expert).astype(np.float64)
    b = path_array(autonomous).astype(np.float64)
    for name, s in (("expert", a), ("autonomous", b)):
        if s.ndim != 2 or s.shape[1] != 2 or s.shape[0] < 1:
            raise ValueError(f"{name} trajectory must have shape [T, 2], got {s.shape}")
        if not np.all(np.isfinite(s)):
            raise ValueError(f"{name} trajectory contains NaN or inf")
    res = check_resolution(resolution)  # -1 gave a negative distance, NaN a NaN
    from scipy.spatial import cKDTree

    d, _ = cKDTree(b).query(a)
    return float(np.mean(d) * res)
