"""Results of the MCMC posterior: samples, diagnostics and the §5 selection."""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import numpy as np

from rabrl_jax.engine import selection
from rabrl_jax.engine.mcmc.diagnostics import check_bins, diagnose, histogram, warning_list
from rabrl_jax.engine.support import DEFAULT_MASS_TOL, Support, check_mass_tol

__all__ = ["MCMCDiagnostics", "MCMCResult"]


class MCMCDiagnostics(NamedTuple):
    """Convergence and cost diagnostics of an MCMC run.

    Attributes:
      rhat: ``[D]`` rank-normalised split R-hat (``blackjax.rhat``, Vehtari et al. 2021).
      ess_bulk: ``[D]`` bulk effective sample size over all chains (``blackjax.ess_bulk``).
      divergences: ``[C]`` divergent transitions per chain (NUTS; 0 for the others).
      acceptance_rate: ``[C]`` mean acceptance probability per chain.
      step_size: ``[C]`` adapted step size (``[C, D]`` proposal scales for ``"rwm"``).
      grad_evals: ``[C]`` log-density evaluations during sampling (leapfrog steps for NUTS,
        one per sample for MALA, ``D`` per sample for RWM).
      warmup_seconds: wall time of the warm-up (includes its compilation).
      compile_seconds: compilation time of the sampling loop.
      sampling_seconds: wall time of sampling after compilation.
    """

    rhat: np.ndarray
    ess_bulk: np.ndarray
    divergences: np.ndarray
    acceptance_rate: np.ndarray
    step_size: np.ndarray
    grad_evals: np.ndarray
    warmup_seconds: float
    compile_seconds: float
    sampling_seconds: float


@dataclasses.dataclass(frozen=True, eq=False)
class MCMCResult:
    """Samples of a continuous posterior and what §5 selects from them.

    Provides the same ``marginals()`` / ``values`` interface as :class:`rabrl_jax.Posterior`,
    so :func:`rabrl_jax.risk_averse_weights` and :func:`rabrl_jax.select_weights` work on it.

    Attributes:
      samples: ``[C, S, D]`` weight samples (chains, samples, features), float64.
      log_density: ``[C, S]`` unnormalised log-posterior of each sample (in the sampler's
        unconstrained space, i.e. including the log-Jacobian for a box prior).
      values: ``[K]`` bin centres (default ``W = (-2, -1, 0, 1)``).
      diagnostics: :class:`MCMCDiagnostics`.
      warnings: messages for R-hat above ``max_rhat``, bulk ESS below ``min_ess``, and
        divergences; empty when all is well.
      sampler: ``"nuts"``, ``"mala"`` or ``"rwm"`` (or ``"given"`` for :meth:`from_samples`).
      beta: demonstrator confidence (``None`` outside :func:`mcmc_posterior`).
      step_cost: the step cost ``c`` used (``None`` outside :func:`mcmc_posterior`).
      prior: the continuous prior (``None`` outside :func:`mcmc_posterior`).
      min_ess, max_rhat: the warning thresholds.
    """

    samples: np.ndarray
    log_density: np.ndarray
    values: np.ndarray
    diagnostics: MCMCDiagnostics
    warnings: tuple[str, ...]
    sampler: str = "given"
    beta: float | None = None
    step_cost: float | None = None
    prior: Any = None
    min_ess: float = 400.0
    max_rhat: float = 1.01

    @classmethod
    def from_samples(
        cls, samples, *, bins=None, min_ess: float | None = None, max_rhat: float = 1.01
    ) -> MCMCResult:
        """Wrap given samples ``[C, S, D]`` (``[S, D]`` is one chain) with diagnostics.

        Raises:
          ValueError: on a wrong shape, non-finite samples or bad bins.
        """
        x = np.asarray(samples, np.float64)
        if x.ndim == 2:
            x = x[None]
        if x.ndim != 3 or min(x.shape) < 1:
            raise ValueError(f"samples must have shape [C, S, D], got {np.shape(samples)}")
        if not np.all(np.isfinite(x)):
            raise ValueError("samples contain NaN or inf")
        values = check_bins(bins)
        C = x.shape[0]
        min_ess = 100.0 * C if min_ess is None else float(min_ess)
        rhat, ess = diagnose(x)
        zeros = np.zeros(C)
        diag = MCMCDiagnostics(rhat, ess, zeros.astype(int), zeros, zeros, zeros, 0.0, 0.0, 0.0)
        warns = warning_list(rhat, ess, diag.divergences, min_ess, max_rhat)
        x.setflags(write=False)
        return cls(
            x, np.zeros(x.shape[:2]), values, diag, warns, min_ess=min_ess, max_rhat=max_rhat
        )

    @property
    def num_chains(self) -> int:
        return self.samples.shape[0]

    @property
    def num_samples(self) -> int:
        """Samples per chain."""
        return self.samples.shape[1]

    @property
    def num_features(self) -> int:
        return self.samples.shape[2]

    @property
    def flat_samples(self) -> np.ndarray:
        """``[C * S, D]`` all chains pooled."""
        return self.samples.reshape(-1, self.num_features)

    @property
    def ok(self) -> bool:
        """No warnings."""
        return not self.warnings

    def marginals(self) -> np.ndarray:
        """``[D, K]`` histogram of each feature's samples on the bins (§4-5).

        Bin ``k`` is centred on ``values[k]``; edges are the midpoints between centres, and the
        end bins are open (a sample below ``values[0]`` counts in the first bin, one above
        ``values[-1]`` in the last). A sample exactly on an edge counts in the upper bin.
        """
        return histogram(self.flat_samples, self.values)

    def entropy(self) -> np.ndarray:
        """``[D]`` normalised Shannon entropy of the histogram marginals (3.14), in ``[0, 1]``."""
        return selection.normalized_entropy(self.marginals())

    def mean(self) -> np.ndarray:
        """``[D]`` posterior mean (sample mean over all chains)."""
        return self.flat_samples.mean(0)

    def std(self) -> np.ndarray:
        """``[D]`` posterior standard deviation of the samples."""
        x = self.flat_samples
        return x.std(0, ddof=1) if x.shape[0] > 1 else np.zeros(self.num_features)

    def credible_interval(self, prob: float = 0.9) -> np.ndarray:
        """``[D, 2]`` equal-tailed credible interval ``(lower, upper)`` per feature."""
        p = float(prob)
        if not (0.0 < p < 1.0):
            raise ValueError(f"prob must be in (0, 1), got {prob!r}")
        q = np.quantile(self.flat_samples, [0.5 - p / 2, 0.5 + p / 2], axis=0)
        return q.T

    def mcse_mean(self) -> np.ndarray:
        """``[D]`` Monte Carlo standard error of :meth:`mean`: ``std / sqrt(bulk ESS)``."""
        return self.std() / np.sqrt(np.maximum(self.diagnostics.ess_bulk, 1.0))

    def risk_floor(self) -> float:
        """Upper bound on the weight of a flagged feature: the lower edge of the lowest bin,
        ``values[0] - (values[1] - values[0]) / 2``.

        For the default bins ``(-2, -1, 0, 1)`` this is ``-2.5``, the lower bound of the
        default box prior, so no sample (and no posterior mean) lies below it; the lowest bin
        *centre* would not do, since a certain feature's sample mean can lie below it (e.g.
        ``-2.2``) and the unknown feature would then be cheaper than a known-bad one.
        """
        v = self.values
        return float(v[0] - 0.5 * (v[1] - v[0]))

    def risk_averse_weights(self, epsilon) -> np.ndarray:
        """Risk-averse weights (§5) from the samples: per feature, if the histogram entropy
        is ``>= 1 - epsilon``, ``min(risk_floor(), min_j mean_j)`` (never above any feature's
        sample mean), else the *sample* mean.

        Same as :func:`rabrl_jax.risk_averse_weights` on this object.

        Returns:
          ``[D]`` for a scalar ``epsilon``, ``[E, D]`` for an array.
        """
        return selection.risk_averse_weights(self, epsilon)

    def support(self, *, mass_tol: float = DEFAULT_MASS_TOL) -> Support:
        """The pooled samples as an equally weighted support (:meth:`Support.from_samples`):
        repeated samples are merged, nothing is dropped (``mass_tol`` is only checked, for the
        same call as :meth:`rabrl_jax.Posterior.support`)."""
        check_mass_tol(mass_tol)
        return Support.from_samples(self.flat_samples)

    def ess_per_second(self) -> float:
        """Minimum bulk ESS over features divided by the sampling wall time (after
        compilation); ``nan`` without timing."""
        s = self.diagnostics.sampling_seconds
        return float(np.min(self.diagnostics.ess_bulk) / s) if s > 0 else float("nan")

    def summary(self, feature_names=None, prob: float = 0.9) -> str:
        """A self-contained plain-text report: run settings, a per-feature table (mean, sd,
        credible interval, R-hat, bulk ESS, histogram entropy, marginal over the bins), and
        any warnings, each on a line starting with ``WARNING``."""
        D = self.num_features
        names = [f"w{i}" for i in range(D)] if feature_names is None else list(feature_names)
        if len(names) != D:
            raise ValueError(f"feature_names has {len(names)} names for {D} features")
        d = self.diagnostics
        lines = [
            f"MCMC posterior ({self.sampler}): {self.num_chains} chains x {self.num_samples} "
            f"samples, D = {D}"
            + (f", beta = {self.beta:g}" if self.beta is not None else "")
            + (f", step cost = {self.step_cost:.4g}" if self.step_cost is not None else ""),
        ]
        if self.prior is not None:
            lines.append(f"prior: {self.prior!r}")
        acc = ", ".join(f"{a:.2f}" for a in np.atleast_1d(d.acceptance_rate))
        lines.append(
            f"acceptance per chain: {acc}; divergences: {int(np.sum(d.divergences))}; "
            f"warm-up {d.warmup_seconds:.2f} s, sampling {d.sampling_seconds:.2f} s "
            f"(+{d.compile_seconds:.2f} s compile)"
        )
        if d.sampling_seconds > 0:
            lines.append(
                f"min bulk ESS per second (after compilation): {self.ess_per_second():.1f}"
            )
        bins = " ".join(f"{v:g}" for v in self.values)
        lines.append(f"bins centred on: {bins}")
        lo_name, hi_name = f"{50 - 50 * prob:g}%", f"{50 + 50 * prob:g}%"
        w = max(8, max(len(n) for n in names))
        header = (
            f"{'feature':<{w}} {'mean':>8} {'sd':>8} {lo_name:>8} {hi_name:>8} {'R-hat':>7} "
            f"{'ESS':>8} {'entropy':>8}  marginal"
        )
        lines.append(header)
        lines.append("-" * len(header))
        mean, sd, ci = self.mean(), self.std(), self.credible_interval(prob)
        marg, ent = self.marginals(), self.entropy()
        for i in range(D):
            m = " ".join(f"{p:.2f}" for p in marg[i])
            lines.append(
                f"{names[i]:<{w}} {mean[i]:>8.3f} {sd[i]:>8.3f} {ci[i, 0]:>8.3f} {ci[i, 1]:>8.3f} "
                f"{d.rhat[i]:>7.3f} {d.ess_bulk[i]:>8.0f} {ent[i]:>8.3f}  [{m}]"
            )
        if self.warnings:
            for msg in self.warnings:
                lines.append(f"WARNING: {msg}")
        else:
            lines.append(
                f"convergence: ok (R-hat <= {self.max_rhat}, bulk ESS >= {self.min_ess:g})"
            )
        return "\n".join(lines)

    def __repr__(self) -> str:
        return (
            f"MCMCResult(sampler={self.sampler!r}, chains={self.num_chains}, "
            f"samples={self.num_samples}, D={self.num_features}, warnings={len(self.warnings)})"
        )
