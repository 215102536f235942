"""User-facing functions of the demonstrator model (SPEC 2)."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from rabrl_jax.engine.demonstrations import Demonstration
from rabrl_jax.engine.mdp.forward import forward_visitation, log_policy
from rabrl_jax.engine.mdp.grid import (
    REACH,
    GridMDP,
    SolverOptions,
    goal_masks,
    reward_map,
)
from rabrl_jax.engine.mdp.likelihood import as_demo_list, demo_arrays, demo_log_likelihood
from rabrl_jax.engine.mdp.solver import ValueResult, soft_value_iteration
from rabrl_jax.engine.validation import check_beta, check_step_cost, check_weights


def log_likelihood(
    mdp: GridMDP,
    demos,
    weights,
    *,
    beta: float,
    step_cost: float,
    options: SolverOptions | None = None,
) -> jax.Array:
    """Log-likelihood of demonstrations, summed over them (SPEC 2, (3.6)-(3.9)).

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
    arrays = demo_arrays(mdp, demos)
    st = mdp.static(options)
    if isinstance(weights, jax.core.Tracer):
        w = weights
    else:
        w = jnp.asarray(check_weights(mdp, weights), mdp.dtype)
    return _log_likelihood_jit(w, jnp.asarray(beta, mdp.dtype), c, arrays, mdp.dynamics, st)


@functools.partial(jax.jit, static_argnums=(5,))
def _log_likelihood_jit(w, beta, c, arrays, dyn, st):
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
    its goal (SPEC 2, (3.8)): the start distribution is pushed forward through the policy, mass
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
    beta = check_beta(beta)
    c = check_step_cost(step_cost)
    (demo,) = as_demo_list(demo)
    mdp.validate(demo)
    w = check_weights(mdp, weights)
    if w.ndim != 1:
        raise ValueError(f"weights must have shape [D], got {w.shape}")
    st = mdp.static(options)
    return _efc_jit(
        jnp.asarray(w, mdp.dtype),
        jnp.asarray(beta, mdp.dtype),
        c,
        jnp.asarray(demo.cells[0]),
        jnp.asarray(demo.cells[-1]),
        mdp.dynamics,
        st,
    )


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
    beta = check_beta(beta)
    c = check_step_cost(step_cost)
    (demo,) = as_demo_list(demo)
    mdp.validate(demo)
    w = jnp.asarray(check_weights(mdp, weights), mdp.dtype)
    st = mdp.static(options)
    return _visitation_jit(
        w,
        jnp.asarray(beta, mdp.dtype),
        c,
        jnp.asarray(demo.cells[0]),
        jnp.asarray(demo.cells[-1]),
        mdp.dynamics,
        st,
    )


@functools.partial(jax.jit, static_argnums=(6,))
def _visitation_jit(w, beta, c, start, goal, dyn, st):
    r = reward_map(dyn.features, beta * w, c)
    gm = goal_masks(goal[None], r.shape)[0]
    vals = soft_value_iteration(r, gm, dyn, st)
    lp = log_policy(vals.values, r, dyn, st)
    init = jnp.zeros(r.shape, r.dtype).at[start[0], start[1]].set(1.0)
    return forward_visitation(lp, init, gm, dyn, st)[0]


@functools.partial(jax.jit, static_argnums=(6,))
def _efc_jit(w, beta, c, start, goal, dyn, st):
    d = _visitation_jit(w, beta, c, start, goal, dyn, st)
    return jnp.einsum("hw,hwd->d", d, dyn.features)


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
    (SPEC 2), with the convergence flag and the number of sweeps."""
    beta = check_beta(beta)
    c = check_step_cost(step_cost)
    H, W = mdp.shape
    g = tuple(int(v) for v in goal)
    if not (0 <= g[0] < H and 0 <= g[1] < W) or not mdp.passable_np[g]:
        raise ValueError(f"goal {g} is off the map or impassable")
    w = jnp.asarray(check_weights(mdp, weights), mdp.dtype)
    st = mdp.static(options)
    res = _values_jit(w, jnp.asarray(beta, mdp.dtype), c, jnp.asarray(g), mdp.dynamics, st)
    return ValueResult(
        jnp.where(res.values > REACH, res.values, -jnp.inf), res.converged, res.num_iters
    )


@functools.partial(jax.jit, static_argnums=(5,))
def _values_jit(w, beta, c, goal, dyn, st):
    r = reward_map(dyn.features, beta * w, c)
    return soft_value_iteration(r, goal_masks(goal[None], r.shape)[0], dyn, st)
