"""Convergence diagnostics and histogram bins of MCMC samples (§4-5).

R-hat and bulk ESS are blackjax's rank-normalised split R-hat and bulk effective sample size
(Vehtari et al. 2021); the histogram marginals on user bins and their normalised entropy
(§3 (3.14)) feed the risk-averse selection of §5.
"""

from __future__ import annotations

import blackjax
import jax
import jax.numpy as jnp
import numpy as np

from rabrl_jax.engine import selection
from rabrl_jax.engine.priors.continuous import DEFAULT_BINS

__all__ = [
    "DEFAULT_BIN_VALUES",
    "bin_edges",
    "check_bins",
    "diagnose",
    "histogram",
    "histogram_entropy",
    "warning_list",
]

DEFAULT_BIN_VALUES = DEFAULT_BINS
"""Default bin centres: the source's value set ``W`` (§3)."""


def bin_edges(values: np.ndarray) -> np.ndarray:
    """``[K - 1]`` interior edges (midpoints between consecutive centres ``values [K]``)."""
    return 0.5 * (values[1:] + values[:-1])


def check_bins(bins) -> np.ndarray:
    """``[K]`` read-only float64 bin centres; ``None`` is :data:`DEFAULT_BIN_VALUES`.

    Raises:
      ValueError: fewer than 2 centres, non-finite or not strictly increasing.
    """
    v = np.asarray(DEFAULT_BIN_VALUES if bins is None else bins, dtype=np.float64).ravel()
    if v.size < 2:
        raise ValueError(f"bins needs at least 2 bin centres, got {v.tolist()}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"bins must be finite, got {v.tolist()}")
    if np.any(np.diff(v) <= 0):
        raise ValueError(f"bins must be strictly increasing bin centres, got {v.tolist()}")
    v.setflags(write=False)
    return v


def histogram(x: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``[D, K]`` histogram of each column of ``x [N, D]`` on the bins centred on ``values``.

    Edges are the midpoints between centres; the end bins are open (a sample below
    ``values[0]`` counts in the first bin, one above ``values[-1]`` in the last). A sample
    exactly on an edge counts in the upper bin.
    """
    idx = np.searchsorted(bin_edges(values), x, side="right")  # [N, D] in 0..K-1
    K = values.size
    counts = np.stack([np.bincount(idx[:, i], minlength=K) for i in range(x.shape[1])])
    return counts / x.shape[0]


def histogram_entropy(x: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``[D]`` normalised entropy (3.14) of :func:`histogram`, in ``[0, 1]``."""
    return selection.normalized_entropy(histogram(x, values))


@jax.jit
def _rhat_ess(x):
    return blackjax.rhat(x, chain_axis=0, sample_axis=1), blackjax.ess_bulk(
        x, chain_axis=0, sample_axis=1
    )


def diagnose(samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(rhat [D], ess_bulk [D])`` of ``samples [C, S, D]`` with blackjax's rank-normalised
    split R-hat and bulk ESS (NaN with fewer than 4 samples per chain)."""
    C, S, D = samples.shape
    if S < 4:
        nan = np.full(D, np.nan)
        return nan, nan
    x = jnp.asarray(samples, jnp.float64 if jax.config.jax_enable_x64 else jnp.float32)
    rhat, ess = _rhat_ess(x)
    return np.asarray(rhat, np.float64).reshape(D), np.asarray(ess, np.float64).reshape(D)


def warning_list(rhat, ess, divergences, min_ess: float, max_rhat: float) -> tuple[str, ...]:
    """Messages for R-hat above ``max_rhat``, bulk ESS below ``min_ess`` and divergences."""
    out = []
    bad = np.flatnonzero(~(rhat <= max_rhat))
    if bad.size:
        out.append(
            f"R-hat above {max_rhat} for feature(s) {bad.tolist()} (max "
            f"{np.nanmax(rhat) if np.any(np.isfinite(rhat)) else float('nan'):.3f}): the chains "
            "have not mixed; run longer (num_warmup, num_samples) or check the model"
        )
    low = np.flatnonzero(~(ess >= min_ess))
    if low.size:
        out.append(
            f"bulk ESS below {min_ess:g} for feature(s) {low.tolist()} (min "
            f"{np.nanmin(ess) if np.any(np.isfinite(ess)) else float('nan'):.0f}): Monte Carlo "
            "error is large; draw more samples"
        )
    nd = int(np.sum(divergences))
    if nd:
        out.append(
            f"{nd} divergent transition(s): the sampler may be biased near sharp edges of the "
            "posterior (e.g. the step-cost convergence bound or a box prior)"
        )
    return tuple(out)
