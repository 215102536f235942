"""The demonstrator policy and the forward (visitation) pass (§2, (3.8))."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from rabrl_jax.engine.mdp.bellman import action_values, logsumexp_list, neighbours, push
from rabrl_jax.engine.mdp.spec import NEG, Dynamics, SolveSpec, forward_tol

FORWARD_BLOCK = 8
"""Forward-pass steps between checks of the remaining mass."""


def log_policy(values: jax.Array, reward: jax.Array, dyn: Dynamics, st: SolveSpec) -> jax.Array:
    """``log pi(a | s) = Q(s, a) - logsumexp_b Q(s, b)`` as ``[A, H, W]`` (§2).

    Unavailable moves and unreachable cells get :data:`NEG`-like values.
    """
    q = action_values(neighbours(values, st.offsets, NEG), reward, dyn, st)
    lse = logsumexp_list(q)
    return jnp.stack([qa - lse for qa in q])


def move_probs(logpi: jax.Array, dyn: Dynamics, st: SolveSpec) -> list[jax.Array]:
    """Probability of actually moving along each direction under the policy (with slip)."""
    pi = jnp.exp(logpi)
    if st.slip == 0.0:
        return [pi[a] for a in range(pi.shape[0])]
    n = dyn.num_available.astype(pi.dtype)
    many = n > 1.5
    p_other = jnp.where(many, st.slip / jnp.maximum(n - 1.0, 1.0), 0.0)
    p_self = jnp.where(many, 1.0 - st.slip, 1.0)
    return [
        jnp.where(dyn.available[a], p_self * pi[a] + p_other * (1.0 - pi[a]), 0.0)
        for a in range(pi.shape[0])
    ]


def forward_visitation(
    logpi: jax.Array, init: jax.Array, goal_mask: jax.Array, dyn: Dynamics, st: SolveSpec
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Expected state visitation ``D(s) = sum_t mu_t(s)`` from an initial measure (§2, (3.8)).

    Pushes ``mu_0 = init`` forward through the policy, ``mu_{t+1}(s') = gamma sum_s mu_t(s)
    P(s' | s)``, absorbing mass at the goal (the goal is never counted), until
    ``sum |mu_t| < tol * sum |mu_0|`` or ``max_iters`` steps. ``init`` may be a signed measure
    (the adjoint pass of :func:`demo_log_likelihood`'s gradient).

    Args:
      logpi: ``[A, H, W]`` log policy.
      init: ``[H, W]`` initial measure.
      goal_mask: ``[H, W]`` bool.
      dyn, st: the grid.

    Returns:
      ``(visitation [H, W], converged, steps)``.
    """
    probs = move_probs(logpi, dyn, st)
    keep = (~goal_mask).astype(init.dtype)
    mu0 = init * keep
    scale = jnp.sum(jnp.abs(mu0))
    tol = forward_tol(st)

    def cond(carry):
        mu, _, it = carry
        return (jnp.sum(jnp.abs(mu)) > tol * scale) & (it < st.max_iters * 4)

    # pull form: mu'(s) = sum_a P(a at s - o_a) mu(s - o_a), with the incoming move
    # probabilities shifted once, outside the loop (one pad per step instead of one per move)
    incoming = [push([p], [o]) * keep for p, o in zip(probs, st.offsets, strict=True)]
    back = tuple((-dr, -dc) for dr, dc in st.offsets)

    def step(mu):
        nb = neighbours(mu, back, 0.0)
        nxt = incoming[0] * nb[0]
        for p_in, m in zip(incoming[1:], nb[1:], strict=True):
            nxt = nxt + p_in * m
        return st.discount * nxt if st.discount != 1.0 else nxt

    def body(carry):  # FORWARD_BLOCK steps per convergence check
        mu, acc, it = carry
        for _ in range(FORWARD_BLOCK):
            mu = step(mu)
            acc = acc + mu
        return mu, acc, it + FORWARD_BLOCK

    mu, acc, it = jax.lax.while_loop(cond, body, (mu0, mu0, jnp.array(0, jnp.int32)))
    return acc, jnp.sum(jnp.abs(mu)) <= tol * scale, it
