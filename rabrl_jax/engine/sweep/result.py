"""The results of a sweep: :class:`SweepResult` (posterior, marginals, entropies, weights, risk)
and :class:`SweepStats` (how it ran)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from rabrl_jax.engine import selection
from rabrl_jax.engine.budget import SweepEstimate
from rabrl_jax.engine.posterior import Posterior

__all__ = ["SweepResult", "SweepStats"]


@dataclasses.dataclass(frozen=True)
class SweepStats:
    """How a sweep ran.

    Attributes:
      num_chunks: chunks in the plan.
      chunk: rows per chunk.
      computed_chunks: chunks solved in this call (by this process).
      loaded_rows: rows read from the store instead of solved.
      num_devices: devices per process.
      seconds: wall time of the whole call.
      solve_seconds: wall time spent in value iteration.
      cell_action_updates: useful updates done by the solves of this call (``sum`` over rows
        and goals of ``sweeps x cells x actions``).
      executed_updates: updates the devices executed, padding included: a batched solve runs
        until its slowest row on each device has converged (``executed >= useful``).
      estimate: the :class:`SweepEstimate` made before running.
    """

    num_chunks: int
    chunk: int
    computed_chunks: int
    loaded_rows: int
    num_devices: int
    seconds: float
    solve_seconds: float
    cell_action_updates: float
    executed_updates: float
    estimate: SweepEstimate


@dataclasses.dataclass(frozen=True, eq=False)
class SweepResult:
    """Everything a ``beta x epsilon`` sweep gives (``B`` betas, ``E`` epsilons, ``D``
    features, ``K`` values, ``T`` test cases).

    Attributes:
      posterior: :class:`rabrl_jax.Posterior` with a leading ``[B]`` axis.
      betas: ``[B]``.
      epsilons: ``[E]``.
      marginals: ``[B, D, K]`` (3.13).
      entropy: ``[B, D]`` normalised marginal entropy (3.14).
      mean: ``[B, D]`` posterior mean weights.
      weights: ``[B, E, D]`` risk-averse weights (§5).
      risk: ``[B, E, T]`` fraction of the planned path on the dangerous feature, or ``None``.
      path_length: ``[B, E, T]`` planned path length in metres, or ``None``.
      test_names: ``T`` names of the test cases (empty without tests).
      stats: :class:`SweepStats`.
    """

    posterior: Posterior
    betas: np.ndarray
    epsilons: np.ndarray
    marginals: np.ndarray
    entropy: np.ndarray
    mean: np.ndarray
    weights: np.ndarray
    risk: np.ndarray | None
    path_length: np.ndarray | None
    test_names: tuple[str, ...]
    stats: SweepStats

    @property
    def values(self) -> np.ndarray:
        """``[K]`` the value set ``W``."""
        return self.posterior.space.values

    def select(self, epsilons) -> np.ndarray:
        """Risk-averse weights ``[B, E', D]`` for other epsilons; no value iteration."""
        eps = np.atleast_1d(np.asarray(epsilons, np.float64))
        return selection.select_weights(self.marginals, self.values, eps)

    def rows(self, feature_names: Sequence[str] | None = None) -> list[dict]:
        """The results table: one dict per ``(beta, epsilon)`` cell with the selected weight
        and entropy of each feature, and the mean risk and path length over the tests."""
        D = self.weights.shape[-1]
        names = list(feature_names) if feature_names is not None else [f"f{i}" for i in range(D)]
        if len(names) != D:
            raise ValueError(f"{len(names)} feature names for {D} features")
        out = []
        for b, beta in enumerate(self.betas):
            for e, eps in enumerate(self.epsilons):
                row = {"beta": float(beta), "epsilon": float(eps)}
                for i, n in enumerate(names):
                    row[f"weight_{n}"] = float(self.weights[b, e, i])
                for i, n in enumerate(names):
                    row[f"entropy_{n}"] = float(self.entropy[b, i])
                if self.risk is not None:
                    row["risk"] = float(np.mean(self.risk[b, e]))
                    row["path_length"] = float(np.mean(self.path_length[b, e]))
                out.append(row)
        return out
