"""The support of a posterior: the weight vectors that carry its mass, with their probabilities.

A posterior over reward weights, exact (:class:`rabrl_jax.Posterior`) or sampled
(:class:`rabrl_jax.MCMCResult`), is used downstream (CVaR planning, plan monitoring,
demonstration queries) as a discrete distribution ``p_k`` over ``K`` weight vectors ``w_k``.
Both posteriors return it from their ``support()`` method as one :class:`Support`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["DEFAULT_MASS_TOL", "Support", "as_support"]

DEFAULT_MASS_TOL = 1e-9
"""Total posterior mass that :meth:`Support.from_log_prob` may drop (the least probable vectors)."""


@dataclasses.dataclass(frozen=True, eq=False)
class Support:
    """A discrete distribution over weight vectors, most probable first.

    Attributes:
      weights: ``[K, D]`` support vectors.
      prob: ``[K]`` their probabilities, summing to 1.
      dropped_mass: posterior mass of the vectors that were left out.
      index: ``[K]`` flat indices into the reward space (exact posteriors), or ``None``.
    """

    weights: np.ndarray
    prob: np.ndarray
    dropped_mass: float = 0.0
    index: np.ndarray | None = None

    @property
    def log_prob(self) -> np.ndarray:
        """``[K]`` ``log prob``."""
        return np.log(self.prob)

    @property
    def size(self) -> int:
        """``K``."""
        return int(self.prob.size)

    @property
    def num_features(self) -> int:
        """``D``."""
        return int(self.weights.shape[1])

    @classmethod
    def from_probabilities(cls, weights, prob) -> Support:
        """A support from given weights ``[K, D]`` and probabilities ``[K]``.

        ``prob`` is normalised; vectors of probability 0 are dropped; the rest are sorted by
        decreasing probability (stable).

        Raises:
          ValueError: on bad shapes, non-finite or negative values, or a zero total.
        """
        w = np.asarray(weights, np.float64)
        p = np.asarray(prob, np.float64)
        if w.ndim != 2 or p.shape != (w.shape[0],) or w.shape[0] < 1:
            raise ValueError(
                f"a (weights, prob) support needs weights [K, D] and prob [K], got "
                f"{w.shape} and {p.shape}"
            )
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(p))) or np.any(p < 0):
            raise ValueError("support weights and probabilities must be finite, prob >= 0")
        if p.sum() <= 0:
            raise ValueError("support probabilities sum to 0")
        keep = p > 0
        order = np.argsort(-p[keep], kind="stable")
        return cls(w[keep][order], (p[keep] / p.sum())[order], 0.0, None)

    @classmethod
    def from_samples(cls, samples) -> Support:
        """Samples ``[S, D]`` as an equally weighted support.

        Repeated samples (e.g. rejections) are merged and their weights added; nothing is
        dropped. Ordered by decreasing count (ties: lexicographic order of the vectors).
        """
        x = np.asarray(samples, np.float64)
        if x.ndim != 2 or x.shape[0] < 1:
            raise ValueError(f"samples must have shape [S, D], got {x.shape}")
        uniq, counts = np.unique(x, axis=0, return_counts=True)
        order = np.argsort(-counts, kind="stable")
        return cls(uniq[order], counts[order] / x.shape[0], 0.0, None)

    @classmethod
    def from_log_prob(cls, log_prob, weights, *, mass_tol: float = DEFAULT_MASS_TOL) -> Support:
        """The support of a log-probability ``[N]`` over the weight vectors ``[N, D]``.

        The least probable vectors whose total mass is at most ``mass_tol`` are dropped
        (reported as ``dropped_mass``; the most probable vector is always kept) and the rest
        renormalised:

        .. math:: p_k = \\frac{e^{\\ell_k}}{\\sum_{j \\in K} e^{\\ell_j}}, \\qquad
            \\sum_{j \\notin K} e^{\\ell_j - \\mathrm{lse}(\\ell)} \\le \\mathrm{mass\\_tol}.

        Raises:
          ValueError: on a ``mass_tol`` outside ``[0, 1)`` or a ``log_prob`` that is not 1-D.
        """
        tol = check_mass_tol(mass_tol)
        lp = np.asarray(log_prob, np.float64)
        if lp.ndim != 1:
            raise ValueError(
                f"the posterior has several betas (log_prob shape {lp.shape}): fit it with one beta"
            )
        from rabrl_jax.engine.logsum import logsumexp

        p = np.exp(lp - logsumexp(lp))
        order = np.argsort(-p, kind="stable")
        tail = np.cumsum(p[order][::-1])[::-1]  # tail[j]: mass of order[j:]
        drop = tail <= tol
        drop[0] = False  # always keep the most probable vector
        k = int(np.argmax(drop)) if drop.any() else p.size
        idx = order[:k]
        dropped = float(tail[k]) if k < p.size else 0.0
        kept = p[idx]
        return cls(np.asarray(weights)[idx], kept / kept.sum(), dropped, idx)


def check_mass_tol(mass_tol) -> float:
    """``mass_tol`` as a float in ``[0, 1)``, or a ``ValueError``."""
    tol = float(mass_tol)
    if not (0.0 <= tol < 1.0):
        raise ValueError(f"mass_tol must be in [0, 1), got {mass_tol!r}")
    return tol


def as_support(posterior, *, mass_tol: float = DEFAULT_MASS_TOL) -> Support:
    """The support of what a planner was given as its posterior.

    Args:
      posterior: a :class:`Support` (used as is); a ``(weights [K, D], prob [K])`` pair
        (:meth:`Support.from_probabilities`); or a posterior, whose ``support(mass_tol=)``
        is called (:meth:`rabrl_jax.Posterior.support`, :meth:`rabrl_jax.MCMCResult.support`).
      mass_tol: passed to the posterior's ``support``.

    Returns:
      :class:`Support`.

    Raises:
      TypeError: on anything else.
    """
    check_mass_tol(mass_tol)
    if isinstance(posterior, Support):
        return posterior
    if isinstance(posterior, tuple) and len(posterior) == 2:
        return Support.from_probabilities(*posterior)
    method = getattr(type(posterior), "support", None)
    if not callable(method):
        raise TypeError(
            "posterior must be a rabrl_jax.Posterior, an MCMC result, a Support or a "
            f"(weights, prob) pair, got {type(posterior).__name__}"
        )
    return posterior.support(mass_tol=mass_tol)
