"""Whether float32 held the digits of a posterior's log-likelihoods, measured (§2, "Precision").

Each step's term of a log-likelihood, ``log pi(a_t | s_t) = Q(s_t, a_t) - V(s_t)``, is a small
difference of soft values of magnitude ``|V|``; the solve's own pass reports the bound
``eps * (T - 1) * max_t |V(s_t)|`` of its rounding error. The bound is far from tight (on a
32x32 map with three demonstrations it says ``1.7e-4`` where the error is ``1e-6``), so when
it exceeds :data:`rabrl_jax.engine.mdp.PRECISION_RTOL` the error is measured: the MAP weight
vector is solved again in float64 (one vector, one program) and a warning is given only when
the float32 log-likelihood differs from it by more than the tolerance.
"""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np

from rabrl_jax.engine import exact
from rabrl_jax.engine.mdp import (
    PRECISION_RTOL,
    GridMDP,
    SolverOptions,
    demo_arrays,
    solver_for,
)

__all__ = ["float64_log_likelihoods", "relative_error", "warn_if_imprecise"]


def relative_error(error, scale) -> float:
    """``max |error| / max(1, |scale|)`` over the finite entries (0 when there are none)."""
    rel = np.abs(np.asarray(error, np.float64)) / np.maximum(1.0, np.abs(np.asarray(scale)))
    rel = rel[np.isfinite(rel)]
    return float(rel.max()) if rel.size else 0.0


def float64_log_likelihoods(mdp: GridMDP, demos, theta, step_cost, options) -> np.ndarray:
    """``[M]`` the per-demonstration log-likelihoods at ``theta = beta w`` ``[D]``, solved in
    float64 (64-bit JAX is switched on for this call only) on the same grid and solver, with
    the solver's float64 tolerance unless ``options`` sets one. It runs as the batched solve
    does (:func:`rabrl_jax.engine.exact.solve_batch`: bucketed map and demonstrations, the
    same XLA options, programs kept on disk with the cache on), one vector on one device, so
    that a new map size or demonstration length inside a bucket compiles nothing."""
    st = mdp.static(options)
    if options is None or options.tol is None:
        st = st._replace(tol=float(solver_for(st).tol[1]))
    with jax.enable_x64(True):
        wide = GridMDP(
            mdp.features_np, mdp.passable_np, mdp.connectivity, slip=mdp.slip,
            dtype=jnp.float64, resolution=mdp.resolution, origin=mdp.origin,
        )  # fmt: skip
        theta = np.asarray(theta, np.float64).reshape(1, -1)
        batch = exact.solve_batch(
            wide, demo_arrays(wide, demos, on_device=False), theta, float(step_cost), st, chunk=1,
            devices=jax.local_devices()[:1], sub_batch=1,
        )  # fmt: skip
        return np.asarray(batch.ll[0], np.float64)


def warn_if_imprecise(
    mdp: GridMDP,
    demos,
    theta,
    step_cost: float,
    options: SolverOptions | None,
    ll,
    rounding,
    what: str,
    stacklevel: int = 3,
) -> float | None:
    """Warn when float32 log-likelihoods ``ll [M]`` at ``theta`` are off by more than
    :data:`PRECISION_RTOL` (relative), measured against a float64 solve when the pass's bound
    ``rounding [M]`` does not already rule it out.

    Returns:
      The measured relative error, or ``None`` when the bound sufficed (no solve).
    """
    if mdp.dtype == jnp.float64 or relative_error(rounding, ll) <= PRECISION_RTOL:
        return None
    ref = float64_log_likelihoods(mdp, demos, theta, step_cost, options)
    ll = np.asarray(ll, np.float64)
    both = np.isfinite(ll) & np.isfinite(ref)
    err = relative_error(ll[both] - ref[both], ref[both])
    if np.any(np.isfinite(ll) != np.isfinite(ref)):
        err = float("inf")
    if err > PRECISION_RTOL:
        warnings.warn(
            f"{what}: {mdp.dtype.name} precision is not enough here: the log-likelihood differs "
            f"from a float64 solve by a relative {err:.2g} (> {PRECISION_RTOL:g}), as values "
            f"of magnitude |V| over long paths leave few digits; use float64 "
            f"(GridMDP(..., dtype=jnp.float64) with jax_enable_x64)",
            RuntimeWarning,
            stacklevel=stacklevel,
        )
    return err
