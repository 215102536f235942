"""Continuous priors over reward weights ``w in R^D`` for the MCMC posterior (§4).

Each prior is a frozen dataclass that owns its log-density and the maps between weight space
and the sampler's unconstrained space. The log-density and the transforms are static methods of
the class taking the prior's two ``[D]`` parameter vectors ``(a, b)`` (see :meth:`params`), so
that a sampler compiled for one class is reused for any parameter values (the class, not the
instance, is the jit cache key)::

    prior = rabrl_jax.priors.BoxPrior(-2.5, 1.5)
    lp = prior.log_prob(w)                # [...] log-density at w [..., D]
    z = prior.to_unconstrained(w)         # numpy, the sampler's space
    w2, logdet = type(prior).forward(*prior.params(D), z)   # jax, with log|dw/dz|
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import gammaln

__all__ = [
    "ContinuousPrior",
    "GaussianPrior",
    "BoxPrior",
    "DirichletSoftmaxPrior",
    "DEFAULT_BINS",
    "default_prior",
    "resolve_continuous",
]


def _as_vector(x, name: str) -> tuple[float, ...]:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim > 1:
        raise ValueError(f"{name} must be a scalar or a 1-D sequence, got shape {a.shape}")
    if a.size == 0:
        raise ValueError(f"{name} is empty")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {np.atleast_1d(a).tolist()}")
    return tuple(float(v) for v in np.atleast_1d(a))


def _broadcast(v: tuple[float, ...], D: int, name: str) -> np.ndarray:
    if len(v) not in (1, D):
        raise ValueError(f"{name} has {len(v)} entries but the map has D = {D} features")
    return np.broadcast_to(np.asarray(v, np.float64), (D,)).copy()


class ContinuousPrior:
    """Base of the continuous priors: two ``[D]`` parameter vectors ``(a, b)``, the log-density
    as a function of them, and the maps between weight space and the unconstrained space.

    Subclasses implement :meth:`params` and :meth:`log_density`; priors with bounded support
    also override :meth:`forward`, :meth:`inverse`, :meth:`in_support` and
    :meth:`default_position`. The default transform is the identity (support ``R^D``).
    """

    def params(self, D: int) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - interface
        """``(a [D], b [D])`` float64 parameter vectors for a map with ``D`` features."""
        raise NotImplementedError

    @staticmethod
    def log_density(a, b, w) -> jax.Array:  # pragma: no cover - interface
        """Log-density at ``w [..., D]`` given the parameters; jit-able."""
        raise NotImplementedError

    @staticmethod
    def forward(a, b, z):
        """Unconstrained ``z [..., D]`` -> ``(w [..., D], log|dw/dz| [...])`` (jax)."""
        return z, jnp.zeros(z.shape[:-1], z.dtype)

    @staticmethod
    def inverse(a, b, w: np.ndarray) -> np.ndarray:
        """Weights ``w [..., D]`` -> unconstrained ``z`` (numpy float64)."""
        return np.asarray(w, np.float64)

    def log_prob(self, w) -> jax.Array:
        """Log-density at ``w [..., D]`` (``-inf`` outside the support). jit-able."""
        w = jnp.asarray(w)
        a, b = (jnp.asarray(p, w.dtype) for p in self.params(w.shape[-1]))
        return type(self).log_density(a, b, w)

    def in_support(self, w) -> np.ndarray:
        """``[...]`` bool: ``w [..., D]`` lies in the (open) support."""
        return np.all(np.isfinite(np.asarray(w, np.float64)), axis=-1)

    def default_position(self, D: int) -> np.ndarray:
        """``[D]`` a central point of the support (the chains start near it)."""
        return np.zeros(D)

    def to_unconstrained(self, w) -> np.ndarray:
        """Weights ``w [..., D]`` -> the sampler's space (numpy)."""
        w = np.asarray(w, np.float64)
        return type(self).inverse(*self.params(w.shape[-1]), w)

    def to_weights(self, z) -> np.ndarray:
        """The sampler's space ``z [..., D]`` -> weights (numpy float64)."""
        z = np.asarray(z, np.float64)
        a, b = self.params(z.shape[-1])
        w, _ = type(self).forward(jnp.asarray(a), jnp.asarray(b), jnp.asarray(z))
        return np.asarray(w, np.float64)


@dataclasses.dataclass(frozen=True)
class GaussianPrior(ContinuousPrior):
    """Independent Gaussian prior ``w_i ~ N(mean_i, scale_i^2)`` (§4).

    .. math:: \\log p(w) = \\sum_i -\\tfrac12 ((w_i - \\mu_i) / s_i)^2 - \\log s_i
              - \\tfrac12 \\log 2\\pi

    Attributes:
      mean: scalar or ``[D]``.
      scale: scalar or ``[D]`` standard deviations, ``> 0``.
    """

    mean: Any = 0.0
    scale: Any = 1.0

    def __post_init__(self):
        object.__setattr__(self, "mean", _as_vector(self.mean, "GaussianPrior mean"))
        s = _as_vector(self.scale, "GaussianPrior scale")
        if min(s) <= 0:
            raise ValueError(f"GaussianPrior scale must be > 0, got {list(s)}")
        object.__setattr__(self, "scale", s)

    def params(self, D: int):
        return _broadcast(self.mean, D, "GaussianPrior mean"), _broadcast(
            self.scale, D, "GaussianPrior scale"
        )

    @staticmethod
    def log_density(a, b, w):
        z = (w - a) / b
        return jnp.sum(-0.5 * z * z - jnp.log(b) - 0.5 * math.log(2 * math.pi), axis=-1)

    def default_position(self, D: int) -> np.ndarray:
        return self.params(D)[0]


@dataclasses.dataclass(frozen=True)
class BoxPrior(ContinuousPrior):
    """Uniform prior on the open box ``low_i < w_i < high_i`` (§4).

    Sampled through ``w = low + (high - low) sigmoid(z)`` (with its log-Jacobian), so the
    gradient samplers never step outside the box.

    Attributes:
      low: scalar or ``[D]``.
      high: scalar or ``[D]``, each ``> low``.
    """

    low: Any = -2.5
    high: Any = 1.5

    def __post_init__(self):
        lo = _as_vector(self.low, "BoxPrior low")
        hi = _as_vector(self.high, "BoxPrior high")
        object.__setattr__(self, "low", lo)
        object.__setattr__(self, "high", hi)
        n = max(len(lo), len(hi))
        if len(lo) not in (1, n) or len(hi) not in (1, n):
            raise ValueError(f"BoxPrior low and high differ in length: {len(lo)} vs {len(hi)}")
        if np.any(np.broadcast_to(lo, (n,)) >= np.broadcast_to(hi, (n,))):
            raise ValueError(f"BoxPrior needs low < high, got low={list(lo)}, high={list(hi)}")

    def params(self, D: int):
        return _broadcast(self.low, D, "BoxPrior low"), _broadcast(self.high, D, "BoxPrior high")

    @staticmethod
    def log_density(a, b, w):
        inside = jnp.all((w > a) & (w < b), axis=-1)
        return jnp.where(inside, -jnp.sum(jnp.log(b - a), axis=-1), -jnp.inf)

    @staticmethod
    def forward(a, b, z):
        w = a + (b - a) * jax.nn.sigmoid(z)
        logdet = jnp.sum(jnp.log(b - a) + jax.nn.log_sigmoid(z) + jax.nn.log_sigmoid(-z), axis=-1)
        return w, logdet

    @staticmethod
    def inverse(a, b, w: np.ndarray) -> np.ndarray:
        u = (np.asarray(w, np.float64) - a) / (b - a)
        return np.log(u) - np.log1p(-u)

    def in_support(self, w) -> np.ndarray:
        w = np.asarray(w, np.float64)
        a, b = self.params(w.shape[-1])
        return np.all((w > a) & (w < b), axis=-1)

    def default_position(self, D: int) -> np.ndarray:
        a, b = self.params(D)
        return 0.5 * (a + b)

    def to_weights(self, z) -> np.ndarray:
        z = np.asarray(z, np.float64)
        a, b = self.params(z.shape[-1])
        return a + (b - a) / (1.0 + np.exp(-z))


@dataclasses.dataclass(frozen=True)
class DirichletSoftmaxPrior(ContinuousPrior):
    """Dirichlet density at ``softmax(w)`` (§3 (3.11)-(3.12), continuous form), made proper.

    .. math::

        \\log p(w) = \\log \\mathrm{Dir}(\\mathrm{softmax}(w); \\alpha)
        + \\log N(\\bar w; 0, s^2), \\qquad \\bar w = \\tfrac1D \\sum_i w_i

    ``softmax`` is invariant to adding a constant to every weight, so the Dirichlet term alone
    is flat along ``(1, ..., 1)`` (improper); the Gaussian on the mean weight ``bar w`` with
    scale ``s = shift_scale`` fixes that direction. As in §3 no Jacobian of ``softmax`` is
    included: the prior of ``w`` *is* the Dirichlet density evaluated at ``softmax(w)``.

    Attributes:
      alpha: ``[D]`` (or scalar) concentrations ``> 0``; a larger ``alpha_i`` prefers feature
        ``i``.
      shift_scale: ``s > 0``.
    """

    alpha: Any = 2.0
    shift_scale: float = 1.0

    def __post_init__(self):
        a = _as_vector(self.alpha, "DirichletSoftmaxPrior alpha")
        if min(a) <= 0:
            raise ValueError(f"DirichletSoftmaxPrior alpha must be > 0, got {list(a)}")
        object.__setattr__(self, "alpha", a)
        s = float(self.shift_scale)
        if not (math.isfinite(s) and s > 0):
            raise ValueError(f"DirichletSoftmaxPrior shift_scale must be > 0, got {s!r}")
        object.__setattr__(self, "shift_scale", s)

    def params(self, D: int):
        return _broadcast(self.alpha, D, "DirichletSoftmaxPrior alpha"), np.full(
            D, self.shift_scale
        )

    @staticmethod
    def log_density(a, b, w):
        logx = jax.nn.log_softmax(w, axis=-1)
        dirichlet = jnp.sum((a - 1.0) * logx, -1) + gammaln(jnp.sum(a, -1)) - gammaln(a).sum(-1)
        s = b[..., 0]
        m = jnp.mean(w, axis=-1) / s
        return dirichlet - 0.5 * m * m - jnp.log(s) - 0.5 * math.log(2 * math.pi)


DEFAULT_BINS = (-2.0, -1.0, 0.0, 1.0)
"""The source's value set ``W`` (§3), the default bin centres."""


def default_prior(bins=None) -> BoxPrior:
    """The prior used when ``prior=None``: uniform on the box spanned by the histogram bins.

    For bin centres ``v_1 < ... < v_K`` (default ``W = (-2, -1, 0, 1)``) the box is
    ``(v_1 - (v_2 - v_1) / 2, v_K + (v_K - v_{K-1}) / 2)`` on every feature, i.e. exactly the
    union of the bins (``(-2.5, 1.5)`` by default). Why a box and not a Gaussian: risk-averse
    selection (§5) flags a feature whose marginal entropy is ``>= 1 - epsilon``. A feature
    with no evidence keeps its prior, and the histogram of a box over equal-width bins is
    uniform (entropy 1 up to Monte Carlo noise, about ``1 - 0.0005`` with 2000 effective
    samples), so the feature is flagged as under the modified uniform prior of the discrete
    posterior. ``GaussianPrior(0, 1)`` gives the bell-shaped histogram ``(0.07, 0.24, 0.38,
    0.31)`` (entropy 0.904 on ``W``): an unseen feature would be taken at the prior mean.
    With unequal bin widths the histogram of an unseen feature is proportional to the widths;
    pass your own prior then.

    Args:
      bins: ``[K]`` increasing bin centres, or ``None`` for ``W``.

    Returns:
      :class:`BoxPrior` with scalar bounds (broadcast over the features).
    """
    v = np.asarray(DEFAULT_BINS if bins is None else bins, np.float64).ravel()
    if v.size < 2 or not np.all(np.isfinite(v)) or np.any(np.diff(v) <= 0):
        raise ValueError(f"bins must be >= 2 increasing finite centres, got {v.tolist()}")
    return BoxPrior(v[0] - 0.5 * (v[1] - v[0]), v[-1] + 0.5 * (v[-1] - v[-2]))


def resolve_continuous(prior, bins=None) -> ContinuousPrior:
    """Accept a :class:`ContinuousPrior`; ``None`` is :func:`default_prior` on ``bins``.

    Raises:
      TypeError: on anything else (e.g. a discrete prior of :mod:`rabrl_jax.engine.priors`).
    """
    if prior is None:
        return default_prior(bins)
    if not isinstance(prior, ContinuousPrior):
        raise TypeError(
            "prior must be a continuous prior (GaussianPrior, BoxPrior, DirichletSoftmaxPrior) "
            f"or None, got {type(prior).__name__}; the discrete priors of "
            "rabrl_jax.engine.priors (uniform, modified_uniform, dirichlet, ...) are for the "
            "discrete posterior"
        )
    return prior
