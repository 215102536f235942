"""User-facing validation of the engine's parameters: clear ``ValueError``s before tracing.

Each validator takes what a user passed and returns it normalised (a ``float``, or a NumPy
array and whether the input was a scalar), or raises a ``ValueError`` that names the parameter,
the value and the rule.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

__all__ = [
    "bool_mask",
    "check_beta",
    "check_betas",
    "check_cell",
    "check_epsilon",
    "check_resolution",
    "check_step_cost",
    "check_weights",
    "integral_cells",
    "path_array",
]


def _numbers(value, name: str, what: str) -> np.ndarray:
    """``value`` as a float64 array, or a ``ValueError`` naming ``name`` and ``value`` for what
    is no number (``None`` became NaN, a bool 1.0, a complex or a list to ``float()`` a
    TypeError)."""
    if value is None or np.asarray(value).dtype == np.bool_:
        raise ValueError(f"{name} must be {what}, got {value!r}")
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {what}, got {value!r}") from None


def check_beta(beta) -> float:
    b = _numbers(beta, "beta", "one finite number >= 0")
    if b.ndim != 0 or not math.isfinite(float(b)) or float(b) < 0:
        raise ValueError(f"beta must be one finite number >= 0, got {beta!r}")
    return float(b)


def check_betas(beta) -> tuple[np.ndarray, bool]:
    b = _numbers(beta, "beta", "a number >= 0 or a 1-D array of them")
    if b.ndim > 1:
        raise ValueError(f"beta must be a scalar or a 1-D array, got shape {b.shape}")
    if b.size == 0:
        raise ValueError("beta is empty")
    if not np.all(np.isfinite(b)) or np.any(b < 0):
        raise ValueError(f"beta must be finite and >= 0, got {np.atleast_1d(b).tolist()}")
    return np.atleast_1d(b), b.ndim == 0


def check_step_cost(step_cost) -> float:
    if step_cost is None:
        raise ValueError(
            "step_cost is required when no reward space is given (so that two weight vectors "
            "are never compared under different step costs); see rabrl_jax.default_step_cost"
        )
    c = float(step_cost)
    if not math.isfinite(c):
        raise ValueError(f"step_cost must be finite, got {step_cost!r}")
    return c


def check_weights(mdp, weights) -> np.ndarray:
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim not in (1, 2) or w.shape[-1] != mdp.num_features:
        raise ValueError(
            f"weights must have shape [D] or [B, D] with D = {mdp.num_features}, got {w.shape}"
        )
    if not np.all(np.isfinite(w)):
        raise ValueError("weights contain NaN or inf")
    return w


def check_epsilon(epsilon) -> tuple[np.ndarray, bool]:
    eps = _numbers(epsilon, "epsilon", "a number in [0, 1] or a 1-D array of them")
    if eps.ndim > 1:
        raise ValueError(f"epsilon must be a scalar or a 1-D array, got shape {eps.shape}")
    if eps.size == 0:
        raise ValueError("epsilon is empty")
    if not np.all(np.isfinite(eps)) or np.any((eps < 0) | (eps > 1)):
        raise ValueError(f"epsilon must be in [0, 1], got {np.atleast_1d(eps).tolist()}")
    return np.atleast_1d(eps), eps.ndim == 0


def _is_integral(v) -> bool:
    """An integer (Python or NumPy) or a finite float with no fractional part; never a bool."""
    if isinstance(v, (bool, np.bool_)):
        return False
    if isinstance(v, numbers.Integral):
        return True
    return isinstance(v, numbers.Real) and float(v).is_integer()


def check_cell(grid, cell, name: str = "cell") -> tuple[int, int]:
    """One grid cell ``(row, col)``, checked: two integral numbers, on the map, passable.

    Integers (Python or NumPy) and integral floats (``5.0``, as read from a CSV file) are
    accepted; a fractional or non-finite coordinate (``5.9``, NaN), a bool or a string is
    refused, never truncated or rounded.

    Args:
      grid: the map: a :class:`rabrl_jax.GridMDP` (its passable mask) or an ``[H, W]`` bool
        array, true where a cell may be entered.
      cell: ``(row, col)``.
      name: what the cell is, for the message (``"start"``, ``"goal"``, ...).

    Returns:
      ``(row, col)`` as Python ints.

    Raises:
      ValueError: naming ``name`` and the cell when it is not a pair of integers, is off the
        ``H x W`` map, or is on an obstacle.
    """
    try:
        vals = tuple(cell)
    except TypeError:
        vals = ()
    if len(vals) != 2 or not all(_is_integral(v) for v in vals):
        raise ValueError(f"{name} must be a (row, col) pair of integers, got {cell!r}")
    r, c = int(vals[0]), int(vals[1])
    passable = getattr(grid, "passable_np", grid)
    H, W = np.shape(passable)
    if not (0 <= r < H and 0 <= c < W):
        raise ValueError(f"{name} {(r, c)} is off the {H}x{W} map")
    if not passable[r, c]:
        raise ValueError(f"{name} {(r, c)} is impassable (an obstacle)")
    return r, c


def check_resolution(resolution) -> float:
    """A map's resolution in metres per cell: a finite number > 0 (-1 gave negative lengths,
    NaN NaN ones)."""
    r = float(resolution)
    if not (math.isfinite(r) and r > 0):
        raise ValueError(f"resolution must be a positive number of metres, got {resolution!r}")
    return r


def bool_mask(mask, name: str) -> np.ndarray:
    """``mask`` as a bool array: booleans, or numbers that are all 0 or 1 (a probability map
    such as 0.5 given in its place is refused, not read as True)."""
    m = np.asarray(mask)
    if m.dtype != np.bool_:
        if not np.all(np.isin(m, (0, 1))):
            raise ValueError(f"{name} must be boolean (or 0/1), got values {np.unique(m)[:5]}")
        m = m.astype(bool)
    return m


def path_array(path) -> np.ndarray:
    """A path's cells as given: a :class:`~rabrl_jax.Demonstration`'s (anything with
    ``cells``), or ``path`` itself, as an array (not yet checked)."""
    return np.asarray(getattr(path, "cells", path))


def integral_cells(cells, name: str = "cells") -> np.ndarray:
    """An array of cell indices as int64, after checking every entry is integral.

    The rule of :func:`check_cell` for arrays: integer arrays, and float arrays whose entries
    are all finite and integral, are accepted; anything else is refused, never truncated.

    Raises:
      ValueError: ``"{name} must be integer (row, col) indices"``.
    """
    arr = np.asarray(cells)
    if arr.dtype == np.bool_ or not (
        np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)
    ):
        raise ValueError(f"{name} must be integer (row, col) indices, got dtype {arr.dtype}")
    if not np.issubdtype(arr.dtype, np.integer):
        if not np.all(np.isfinite(arr)) or not np.all(arr == np.round(arr)):
            raise ValueError(f"{name} must be integer (row, col) indices")
    return arr.astype(np.int64)
