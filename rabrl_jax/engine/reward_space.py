"""The discrete reward space ``W^D`` (§3) and the step cost that makes it converge (§2)."""

from __future__ import annotations

import math

import numpy as np

from rabrl_jax.engine.validation import check_betas

__all__ = [
    "DEFAULT_STEP_COST_MARGIN",
    "RewardSpace",
    "default_step_cost",
    "max_reward",
]

DEFAULT_STEP_COST_MARGIN = 0.5
"""Margin added to the convergence bound of the step cost (§2)."""


class RewardSpace:
    """The discrete reward space ``W^D`` (§3).

    Args:
      values: the value set ``W`` (e.g. ``(-2, -1, 0, 1)``); may be non-uniformly spaced.
        At least 2 distinct finite values.
      num_features: ``D``.

    Attributes:
      values: ``[K]`` float64.
      num_features: ``D``.
      size: ``K ** D``.
      weights: ``[K ** D, D]`` in ``itertools.product(values, repeat=D)`` order (the first
        feature varies slowest).
    """

    def __init__(self, values, num_features: int):
        try:
            v = np.asarray(values, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"the value set W must be numbers, got {values!r}") from None
        if v.ndim > 1:
            raise ValueError(
                f"the value set W must be one list of numbers shared by every feature, got an "
                f"array of shape {list(v.shape)} (one value set per feature is not supported)"
            )
        v = v.ravel()
        if v.size == 0:
            raise ValueError("the value set W is empty")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"the value set W must be finite, got {v.tolist()}")
        if np.unique(v).size != v.size:
            raise ValueError(f"the value set W has repeated values: {v.tolist()}")
        if v.size < 2:
            raise ValueError(f"the value set W needs at least 2 values, got {v.tolist()}")
        if int(num_features) != num_features or num_features < 1:
            raise ValueError(f"num_features must be a positive integer, got {num_features!r}")
        self.values = v
        self.values.setflags(write=False)
        self.num_features = int(num_features)
        self.size = int(v.size) ** self.num_features
        self._weights = None

    @property
    def num_values(self) -> int:
        return int(self.values.size)

    def digits(self, index) -> np.ndarray:
        """``[n, D]`` value index of each feature for flat indices ``[n]``."""
        idx = np.asarray(index, dtype=np.int64)
        return np.stack(np.unravel_index(idx, (self.num_values,) * self.num_features), axis=-1)

    def weights_range(self, start: int, stop: int) -> np.ndarray:
        """Weight vectors ``[stop - start, D]`` with flat indices ``start .. stop - 1``."""
        return self.values[self.digits(np.arange(start, stop, dtype=np.int64))]

    @property
    def weights(self) -> np.ndarray:
        if self._weights is None:
            w = self.weights_range(0, self.size)
            w.setflags(write=False)
            self._weights = w
        return self._weights

    def __repr__(self) -> str:
        return (
            f"RewardSpace(values={self.values.tolist()}, num_features={self.num_features}, "
            f"size={self.size})"
        )


def max_reward(mdp, values) -> float:
    """``max_{w in W^D, s passable} w . phi(s)``: per cell, each feature takes ``max(W)`` where
    ``phi_i >= 0`` and ``min(W)`` where ``phi_i < 0``."""
    v = np.asarray(values, dtype=np.float64)
    phi = mdp.features_np[mdp.passable_np]
    best = np.maximum(phi * v.max(), phi * v.min()).sum(-1)
    return float(best.max())


def default_step_cost(mdp, space, beta, margin: float = DEFAULT_STEP_COST_MARGIN) -> float:
    """The default step cost (§2): the convergence bound plus a margin,

    .. math:: c = \\beta_{max} \\max_{w, s} w \\cdot \\phi(s) + \\log |A| + \\text{margin},

    which for one-hot features is ``beta * max(W) + log(A) + margin``. With several ``beta`` the
    largest is used, so every weight vector and every ``beta`` share one ``c``.
    """
    values = space.values if isinstance(space, RewardSpace) else space
    b = float(np.max(check_betas(beta)[0]))  # a negative beta gave a step cost, silently
    if not (math.isfinite(float(margin)) and float(margin) > 0):
        raise ValueError(f"margin must be a finite number > 0, got {margin!r}")
    return b * max(max_reward(mdp, values), 0.0) + math.log(mdp.num_actions) + float(margin)
