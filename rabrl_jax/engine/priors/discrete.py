"""Priors over the discrete reward space ``W^D`` (§3).

Each prior is a small frozen object with ``log_prob(space) -> [|W|^D]`` (float64 numpy,
normalised over the space, ``-inf`` where the prior is zero)::

    prior = rabrl_jax.engine.priors.modified_uniform()
    prior = rabrl_jax.engine.priors.dirichlet([1.5, 4.0, 1.5])  # prefers feature 1
    prior = rabrl_jax.engine.priors.from_log_prob(my_array)
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from rabrl_jax.engine.logsum import logsumexp

__all__ = [
    "Prior",
    "Uniform",
    "ModifiedUniform",
    "Dirichlet",
    "LogProb",
    "uniform",
    "modified_uniform",
    "dirichlet",
    "from_log_prob",
    "resolve",
]


def _normalise(logp: np.ndarray, name: str) -> np.ndarray:
    z = logsumexp(logp)
    if not np.isfinite(z):
        raise ValueError(f"the {name} prior gives probability 0 to every weight vector")
    return logp - z


def _all_equal(weights: np.ndarray) -> np.ndarray:
    return np.all(weights == weights[:, :1], axis=1)


class Prior:
    """Base class: ``log_prob(space)`` returns ``[|W|^D]`` normalised log-probabilities."""

    name = "prior"

    def log_prob(self, space) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError


@dataclasses.dataclass(frozen=True)
class Uniform(Prior):
    """Every weight vector equally likely."""

    name = "uniform"

    def log_prob(self, space) -> np.ndarray:
        return np.full(space.size, -math.log(space.size))


@dataclasses.dataclass(frozen=True)
class ModifiedUniform(Prior):
    """Modified uniform prior (3.10): uniform, except that vectors whose weights are all equal
    get probability 0 (under equal weights every demonstration looks Boltzmann-optimal)."""

    name = "modified uniform"

    def log_prob(self, space) -> np.ndarray:
        if space.num_features == 1:
            raise ValueError(
                "the modified uniform prior gives probability 0 to every weight vector of one "
                "feature (each has all its weights equal): use rabrl_jax.priors.uniform() "
                "for D = 1 (--prior uniform on the command line)"
            )
        logp = np.where(_all_equal(space.weights), -np.inf, 0.0)
        return _normalise(logp, self.name)


@dataclasses.dataclass(frozen=True)
class Dirichlet(Prior):
    """Dirichlet prior (3.11)-(3.12): the Dirichlet density with concentrations ``alpha`` at
    ``softmax(w)``, normalised over the discrete space.

    .. math:: \\log P(w) \\propto \\sum_i (\\alpha_i - 1) \\log \\mathrm{softmax}(w)_i

    Attributes:
      alpha: ``[D]`` concentrations, each ``> 1``; a larger ``alpha_i`` prefers feature ``i``.
      zero_equal: give the all-equal vectors probability 0 as in (3.10) (default True).
    """

    alpha: tuple
    zero_equal: bool = True
    name = "dirichlet"

    def __post_init__(self):
        a = np.asarray(self.alpha, dtype=np.float64)
        if a.ndim != 1 or a.size < 1:
            raise ValueError(f"dirichlet alpha must be a 1-D sequence, got shape {a.shape}")
        if not np.all(np.isfinite(a)) or np.any(a <= 1.0):
            raise ValueError(f"dirichlet alpha must all be > 1 (finite), got {a.tolist()}")
        object.__setattr__(self, "alpha", tuple(float(v) for v in a))

    def log_prob(self, space) -> np.ndarray:
        a = np.asarray(self.alpha)
        if a.size != space.num_features:
            raise ValueError(
                f"dirichlet alpha has {a.size} entries but the reward space has "
                f"{space.num_features} features"
            )
        from scipy.special import gammaln, log_softmax  # 0.3-0.6 s to import: only here

        w = space.weights
        logx = log_softmax(w, axis=1)
        logp = logx @ (a - 1.0) + gammaln(a.sum()) - gammaln(a).sum()
        if self.zero_equal:
            logp = np.where(_all_equal(w), -np.inf, logp)
        return _normalise(logp, self.name)


@dataclasses.dataclass(frozen=True, eq=False)
class LogProb(Prior):
    """A user-supplied log-prior ``[|W|^D]`` in the space's order (normalised here)."""

    values: np.ndarray
    name = "user"

    def log_prob(self, space) -> np.ndarray:
        v = np.asarray(self.values, dtype=np.float64)
        if v.shape != (space.size,):
            raise ValueError(
                f"the log-prior must have shape [|W|^D] = [{space.size}], got {v.shape}"
            )
        if np.any(np.isnan(v)) or np.any(v == np.inf):
            raise ValueError("the log-prior contains NaN or +inf")
        if v.size > 1 and np.all(v >= 0) and abs(v.sum() - 1.0) < 1e-6 and np.ptp(v) > 0:
            # read as logs, probabilities p give exp(p): a prior of 0.9 against 0.1 becomes
            # 2.46 : 1.11, silently
            raise ValueError(
                "the log-prior looks like probabilities (every entry >= 0, summing to 1): "
                "pass their logarithms, np.log(p) (log-priors that happen to look so can be "
                "shifted by a constant, which does not change the prior)"
            )
        return _normalise(v, self.name)


def uniform() -> Uniform:
    """Plain uniform prior."""
    return Uniform()


def modified_uniform() -> ModifiedUniform:
    """Modified uniform prior (3.10)."""
    return ModifiedUniform()


def dirichlet(alpha, zero_equal: bool = True) -> Dirichlet:
    """Dirichlet-on-softmax prior (3.11)-(3.12)."""
    a = np.asarray(alpha, dtype=np.float64)
    if a.ndim != 1:
        raise ValueError(f"dirichlet alpha must be a 1-D sequence, got shape {a.shape}")
    return Dirichlet(tuple(a), zero_equal)


def from_log_prob(values) -> LogProb:
    """A prior from a user log-prior array ``[|W|^D]``."""
    return LogProb(np.asarray(values, dtype=np.float64))


def resolve(prior) -> Prior:
    """Accept a :class:`Prior` or a log-prior array."""
    if isinstance(prior, Prior):
        return prior
    if prior is None:
        raise ValueError("a prior is required (e.g. rabrl_jax.engine.priors.modified_uniform())")
    if callable(prior):
        name = getattr(prior, "__name__", "the prior")
        raise ValueError(
            f"prior={name}: a prior is an object made by calling its function, e.g. "
            f"rabrl_jax.priors.{name}()"
        )
    if isinstance(prior, str):
        raise ValueError(
            f"prior={prior!r}: a prior is an object, not its name: use "
            "rabrl_jax.priors.uniform(), rabrl_jax.priors.modified_uniform(), "
            "rabrl_jax.priors.dirichlet(alpha), or a log-prior array [|W|^D]"
        )
    return from_log_prob(prior)
