"""The demonstrator model evaluated for users (§2): the log-likelihood, expected feature
counts, state visitation and soft values, with the inputs validated and warnings when a solve
did not converge or float32 cannot hold the digits."""

from __future__ import annotations

import functools
import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from rabrl_jax.engine.demonstrations import Demonstration
from rabrl_jax.engine.mdp.forward import forward_visitation, log_policy
from rabrl_jax.engine.mdp.grid import GridMDP, device_array, device_arrays, goal_masks, reward_map
from rabrl_jax.engine.mdp.likelihood import (
    as_demo_list,
    batch_log_likelihood,
    demo_arrays,
    demo_log_likelihood,
    demo_log_likelihood_plain,
    pad_demo_arrays,
)
from rabrl_jax.engine.mdp.solver import SolverOptions, soft_value_iteration
from rabrl_jax.engine.mdp.spec import REACH, ValueResult, static_spec, tol_argument
from rabrl_jax.engine.validation import check_beta, check_cell, check_step_cost, check_weights

PRECISION_RTOL = 1e-4
"""Relative rounding error of a log-likelihood (or visitation) above which a precision warning
says "use float64" (§2, "Precision")."""


def warn_unconverged(converged, error, tol: float, what: str, stacklevel: int = 3) -> bool:
    """Warn (``RuntimeWarning``) when any solve did not converge; returns whether all did."""
    conv = np.asarray(converged, bool)
    if conv.all():
        return True
    err = np.asarray(error, np.float64)[~conv]
    worst = float(np.max(err)) if err.size else float("nan")
    warnings.warn(
        f"{what}: soft value iteration did not converge for {int((~conv).sum())} of {conv.size} "
        f"solve(s) (estimated remaining error {worst:.3g}, tol {tol:g}): the values are not "
        f"the fixed point; raise SolverOptions.max_iters or cap_factor, or raise step_cost",
        RuntimeWarning,
        stacklevel=stacklevel,
    )
    return False


def warn_precision(rounding, scale, dtype, what: str, stacklevel: int = 3) -> bool:
    """Warn when the estimated rounding error ``rounding`` exceeds ``PRECISION_RTOL * scale``
    (both arrays, elementwise); returns whether the precision is sufficient."""
    rel = np.asarray(rounding, np.float64) / np.maximum(1.0, np.abs(np.asarray(scale, float)))
    rel = rel[np.isfinite(rel)]
    if rel.size == 0 or rel.max() <= PRECISION_RTOL:
        return True
    warnings.warn(
        f"{what}: {jnp.dtype(dtype).name} precision is not enough here: values of magnitude |V| "
        f"over long paths leave an estimated relative rounding error of {rel.max():.2g} "
        f"(> {PRECISION_RTOL:g}); use float64 (GridMDP(..., dtype=jnp.float64) with "
        f"jax_enable_x64)",
        RuntimeWarning,
        stacklevel=stacklevel,
    )
    return False


def check_solves(
    mdp: GridMDP,
    demos,
    weights,
    *,
    beta: float,
    step_cost: float,
    options: SolverOptions | None = None,
    what: str = "check_solves",
    convergence: bool = True,
) -> tuple[bool, bool]:
    """Solve at ``weights`` ``[D]`` or ``[B, D]`` and warn (naming ``what``) when a solve did not
    converge or float32 cannot hold the log-likelihood's digits (§2). For results computed
    inside a trace (MCMC, gradient ascent), checked at their final weights.

    Args:
      convergence: also warn on non-convergence (``False`` where the caller already does).

    Returns:
      ``(converged, precise)``.
    """
    arrays = pad_demo_arrays(demo_arrays(mdp, demos, on_device=False))
    st = mdp.solve_spec(mdp.static(options))
    w = device_array(check_weights(mdp, weights), mdp.dtype)
    b = jnp.asarray(check_beta(beta), mdp.dtype)
    c = check_step_cost(step_cost)
    _, res = jax.device_get(_log_likelihood_checked(w, b, c, *_spec_args(mdp, st, arrays)))
    ok = bool(np.all(res.converged))
    if convergence:
        ok = warn_unconverged(res.converged, res.error, st.tol, what, stacklevel=3)
    fine = warn_precision(res.rounding, res.log_likelihood, mdp.dtype, what, stacklevel=3)
    return ok, fine


def log_likelihood(
    mdp: GridMDP,
    demos,
    weights,
    *,
    beta: float,
    step_cost: float,
    options: SolverOptions | None = None,
) -> jax.Array:
    """Log-likelihood of demonstrations, summed over them (§2, (3.6)-(3.9)).

    ``log P(D | w) = sum_i sum_t log pi_w(a_t | s_t)``, one soft value iteration per distinct
    goal. Differentiable with respect to ``weights`` (feature matching, see
    :func:`demo_log_likelihood`).

    Args:
      mdp: the grid.
      demos: a :class:`Demonstration` or a sequence of them.
      weights: ``[D]`` or ``[B, D]``.
      beta: demonstrator confidence, ``>= 0``.
      step_cost: the step cost ``c`` (required: see :func:`default_step_cost`).
      options: :class:`SolverOptions`.

    Returns:
      A scalar for ``[D]`` weights, ``[B]`` for ``[B, D]``.
    """
    beta = check_beta(beta)
    c = check_step_cost(step_cost)
    arrays = pad_demo_arrays(demo_arrays(mdp, demos, on_device=False))
    st = mdp.solve_spec(mdp.static(options))
    if isinstance(weights, jax.core.Tracer):  # inside a trace: no host-side checks
        b = jnp.asarray(beta, mdp.dtype)
        return _log_likelihood_jit(weights, b, c, *_spec_args(mdp, st, arrays))
    w = device_array(check_weights(mdp, weights), mdp.dtype)
    b = jnp.asarray(beta, mdp.dtype)
    total, res = _log_likelihood_checked(w, b, c, *_spec_args(mdp, st, arrays))
    res = jax.device_get(res)
    warn_unconverged(res.converged, res.error, st.tol, "log_likelihood")
    warn_precision(res.rounding, res.log_likelihood, mdp.dtype, "log_likelihood")
    return total


def _spec_args(mdp: GridMDP, st, *arrays) -> tuple:
    """``(tol, *arrays, dyn, static spec)``: the trailing arguments of the jitted functions
    below, the tolerances an argument (:func:`~rabrl_jax.engine.mdp.spec.tol_argument`) so
    that a new tolerance compiles nothing."""
    tol = device_array(tol_argument(st, mdp.dtype))
    return (tol, *arrays, mdp.solve_dynamics, static_spec(st))


@functools.partial(jax.jit, static_argnums=(6,))
def _log_likelihood_checked(w, beta, c, tol, arrays, dyn, st):
    """``(total, LikelihoodResult without values)`` for ``[D]`` or ``[B, D]`` weights (the
    tolerances ``tol`` as :func:`_spec_args` gives them)."""
    st = st._replace(tol=tol)

    if w.ndim == 1:
        res = demo_log_likelihood_plain(reward_map(dyn.features, beta * w, c), arrays, dyn, st)
        return jnp.sum(res.log_likelihood), res._replace(values=jnp.zeros(()))
    # every (vector, goal) solve in one vmap (batch_log_likelihood: traced once, not twice)
    rewards = jax.vmap(lambda wv: reward_map(dyn.features, beta * wv, c))(w)
    res = batch_log_likelihood(rewards, arrays, dyn, st)
    return jnp.sum(res.log_likelihood, axis=-1), res._replace(values=jnp.zeros(w.shape[:1]))


@functools.partial(jax.jit, static_argnums=(6,))
def _log_likelihood_jit(w, beta, c, tol, arrays, dyn, st):
    st = st._replace(tol=tol)

    def one(wv):
        r = reward_map(dyn.features, beta * wv, c)
        return jnp.sum(demo_log_likelihood(r, arrays, dyn, st))

    if w.ndim == 1:
        return one(w)
    return jax.vmap(one)(w)


def expected_feature_counts(
    mdp: GridMDP,
    demo: Demonstration,
    weights,
    *,
    beta: float,
    step_cost: float,
    options: SolverOptions | None = None,
) -> jax.Array:
    """Expected feature counts ``E[phi] = sum_s D(s) phi(s)`` from the demonstration's start to
    its goal (§2, (3.8)): the start distribution is pushed forward through the policy, mass
    is absorbed at the goal, and the goal is not counted.

    Args:
      mdp: the grid.
      demo: one :class:`Demonstration` (its first cell is the start, its last the goal).
      weights: ``[D]``.
      beta: demonstrator confidence.
      step_cost: the step cost ``c``.

    Returns:
      ``[D]``.
    """
    return _visitation(mdp, demo, weights, beta, step_cost, options, "expected_feature_counts")[1]


def state_visitation(
    mdp: GridMDP,
    demo: Demonstration,
    weights,
    *,
    beta: float,
    step_cost: float,
    options: SolverOptions | None = None,
) -> jax.Array:
    """Expected state visitation ``D(s)`` ``[H, W]`` from the demonstration's start (goal
    excluded), as in :func:`expected_feature_counts`."""
    return _visitation(mdp, demo, weights, beta, step_cost, options, "state_visitation")[0]


def _visitation(mdp, demo, weights, beta, step_cost, options, name: str):
    """Validate the inputs of one visitation (``weights`` ``[D]``), then compute it:
    ``(D [H, W], E[phi] [D])``."""
    beta = check_beta(beta)
    c = check_step_cost(step_cost)
    (demo,) = as_demo_list(demo)
    mdp.validate(demo)
    w = check_weights(mdp, weights)
    if w.ndim != 1:
        raise ValueError(f"weights must have shape [D], got {w.shape}")
    st = mdp.solve_spec(mdp.static(options))
    return _checked_visitation(mdp, demo, device_array(w, mdp.dtype), beta, c, st, name)


@functools.partial(jax.jit, static_argnums=(7,))
def _visitation_jit(w, beta, c, tol, start, goal, dyn, st):
    """``(D [H, W], E[phi] [D], solver converged, forward converged, error, |V(start)|)`` on
    the bucketed map (the feature counts from the same program: padding cells have neither
    visitation nor features, so no program per map size)."""
    st = st._replace(tol=tol)
    r = reward_map(dyn.features, beta * w, c)
    gm = goal_masks(goal[None], r.shape)[0]
    vals = soft_value_iteration(r, gm, dyn, st)
    lp = log_policy(vals.values, r, dyn, st)
    init = jnp.zeros(r.shape, r.dtype).at[start[0], start[1]].set(1.0)
    d, fwd_ok, _ = forward_visitation(lp, init, gm, dyn, st)
    counts = jnp.einsum("hw,hwd->d", d, dyn.features)
    return d, counts, vals.converged, fwd_ok, vals.error, jnp.abs(vals.values[start[0], start[1]])


def _checked_visitation(mdp, demo, w, beta, c, st, what):
    d, counts, ok, fwd_ok, err, v_start = jax.device_get(
        _visitation_jit(
            w,
            jnp.asarray(beta, mdp.dtype),
            c,
            *_spec_args(mdp, st, device_array(demo.cells[0]), device_array(demo.cells[-1])),
        )
    )
    H, W = mdp.shape
    d = d[:H, :W]
    warn_unconverged(ok, err, st.tol, what, stacklevel=4)
    if not bool(fwd_ok):
        warnings.warn(
            f"{what}: the forward pass did not absorb the start's mass within its cap "
            f"(4 * max_iters steps); raise SolverOptions.max_iters",
            RuntimeWarning,
            stacklevel=4,
        )
    # each step's policy carries a relative rounding error of about eps |V|, accumulated over
    # the path (measured: about sqrt(T) eps |V| relative in the expected path length)
    eps = float(jnp.finfo(mdp.dtype).eps)
    rounding = eps * float(v_start) * math.sqrt(len(demo))
    warn_precision(rounding, 1.0, mdp.dtype, what, stacklevel=4)
    return device_arrays(d, counts)


def soft_values(
    mdp: GridMDP,
    goal,
    weights,
    *,
    beta: float,
    step_cost: float,
    options: SolverOptions | None = None,
) -> ValueResult:
    """Soft values ``V [H, W]`` towards ``goal`` ``(row, col)``, ``-inf`` where unreachable
    (§2), with the convergence flag, the sweeps and the estimated error (a warning when it
    did not converge)."""
    beta = check_beta(beta)
    c = check_step_cost(step_cost)
    H, W = mdp.shape
    g = check_cell(mdp, goal, "goal")
    w = device_array(check_weights(mdp, weights), mdp.dtype)
    st = mdp.solve_spec(mdp.static(options))
    b = jnp.asarray(beta, mdp.dtype)
    res = _values_jit(w, b, c, *_spec_args(mdp, st, device_array(g)))
    warn_unconverged(res.converged, res.error, st.tol, "soft_values")
    # cropped and masked on the host: an eager slice or where compiles a program per map size
    v = np.asarray(res.values)[:H, :W]
    return res._replace(values=device_array(np.where(v > REACH, v, -np.inf), v.dtype))


@functools.partial(jax.jit, static_argnums=(6,))
def _values_jit(w, beta, c, tol, goal, dyn, st):
    st = st._replace(tol=tol)
    r = reward_map(dyn.features, beta * w, c)
    return soft_value_iteration(r, goal_masks(goal[None], r.shape)[0], dyn, st)
