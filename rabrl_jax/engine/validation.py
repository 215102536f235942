"""User-facing validation of the engine's parameters: clear ``ValueError``s before tracing.

Each validator takes what a user passed and returns it normalised (a ``float``, or a NumPy
array and whether the input was a scalar), or raises a ``ValueError`` that names the parameter,
the value and the rule.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "check_beta",
    "check_betas",
    "check_cell",
    "check_epsilon",
    "check_step_cost",
    "check_weights",
]


def check_beta(beta) -> float:
    b = float(beta)
    if not math.isfinite(b) or b < 0:
        raise ValueError(f"beta must be a finite number >= 0, got {beta!r}")
    return b


def check_betas(beta) -> tuple[np.ndarray, bool]:
    b = np.asarray(beta, dtype=np.float64)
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
    eps = np.asarray(epsilon, dtype=np.float64)
    if eps.ndim > 1:
        raise ValueError(f"epsilon must be a scalar or a 1-D array, got shape {eps.shape}")
    if eps.size == 0:
        raise ValueError("epsilon is empty")
    if not np.all(np.isfinite(eps)) or np.any((eps < 0) | (eps > 1)):
        raise ValueError(f"epsilon must be in [0, 1], got {np.atleast_1d(eps).tolist()}")
    return np.atleast_1d(eps), eps.ndim == 0


def check_cell(mdp, cell, name: str) -> tuple[int, int]:
    """``cell`` as a passable ``(row, col)`` of the map, or a ``ValueError`` naming ``name``."""
    try:
        r, c = (int(v) for v in cell)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (row, col) pair, got {cell!r}") from None
    H, W = mdp.shape
    if not (0 <= r < H and 0 <= c < W):
        raise ValueError(f"{name} {(r, c)} is off the {H}x{W} map")
    if not mdp.passable_np[r, c]:
        raise ValueError(f"{name} {(r, c)} is impassable (an obstacle)")
    return r, c
