"""Soft value iteration kernels for one reward map (SPEC 2)."""

from __future__ import annotations

from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp

from rabrl_jax.engine.mdp.grid import (
    NEG,
    REACH,
    Dynamics,
    SolveSpec,
)


def neighbours(x: jax.Array, offsets, fill) -> list[jax.Array]:
    """``[x(s + o) for o in offsets]``, ``fill`` outside the grid. ``x`` is ``[H, W]``."""
    H, W = x.shape
    xp = jnp.pad(x, 1, constant_values=fill)
    return [jax.lax.slice(xp, (1 + dr, 1 + dc), (1 + dr + H, 1 + dc + W)) for dr, dc in offsets]


def push(x_list: list[jax.Array], offsets) -> jax.Array:
    """``y(s) = sum_a x_a(s - o_a)``: move the mass ``x_a`` one step along move ``a``."""
    H, W = x_list[0].shape
    out = None
    for x, (dr, dc) in zip(x_list, offsets, strict=True):
        xp = jnp.pad(x, 1)
        y = jax.lax.slice(xp, (1 - dr, 1 - dc), (1 - dr + H, 1 - dc + W))
        out = y if out is None else out + y
    return out


def logsumexp_list(xs: list[jax.Array]) -> jax.Array:
    """Unrolled ``logsumexp`` over a list of equally shaped arrays (finite inputs).

    XLA on CPU runs this about 30x faster than ``logsumexp(stack(xs), axis=0)``.
    """
    m = xs[0]
    for x in xs[1:]:
        m = jnp.maximum(m, x)
    s = jnp.exp(xs[0] - m)
    for x in xs[1:]:
        s = s + jnp.exp(x - m)
    return m + jnp.log(s)


def action_values(v_next: list[jax.Array], r, dyn: Dynamics, st: SolveSpec) -> list[jax.Array]:
    """``Q(s, a)`` for every move from the neighbour values ``v_next[a] = V(s + o_a)``.

    Deterministic: ``Q_a = r + gamma V(s + o_a)``. With slip ``p`` and ``n`` available moves:
    ``Q_a = r + gamma [(1 - p) V(s + o_a) + p / (n - 1) sum_{b != a} V(s + o_b)]`` (SPEC 1-2).
    Unavailable moves get :data:`NEG`.
    """
    g = st.discount
    if st.slip == 0.0:
        if g == 1.0:
            return [r + vn for vn in v_next]
        return [r + g * vn for vn in v_next]
    avail = dyn.available
    vm = [jnp.where(avail[a], vn, 0.0) for a, vn in enumerate(v_next)]
    total = vm[0]
    for x in vm[1:]:
        total = total + x
    n = dyn.num_available.astype(r.dtype)
    many = n > 1.5
    p_other = jnp.where(many, st.slip / jnp.maximum(n - 1.0, 1.0), 0.0)
    p_self = jnp.where(many, 1.0 - st.slip, 1.0)
    out = []
    for a in range(len(v_next)):
        ev = p_self * vm[a] + p_other * (total - vm[a])
        out.append(jnp.where(avail[a], r + g * ev, NEG))
    return out


def bellman(v, r, goal_mask, dyn: Dynamics, st: SolveSpec):
    """One synchronous soft Bellman sweep (SPEC 2); ``V(g) = 0``, impassable cells ``NEG``."""
    q = action_values(neighbours(v, st.offsets, NEG), r, dyn, st)
    new = logsumexp_list(q)
    fixed = jnp.where(goal_mask, 0.0, NEG).astype(v.dtype)
    return jnp.where(dyn.passable & ~goal_mask, jnp.maximum(new, NEG), fixed)


class ValueResult(NamedTuple):
    """Soft value iteration output for one goal.

    Attributes:
      values: ``[H, W]`` soft values (``NEG`` where the goal cannot be reached).
      converged: bool scalar.
      num_iters: int scalar, sweeps done.
    """

    values: jax.Array
    converged: jax.Array
    num_iters: jax.Array


def soft_value_iteration(
    reward: jax.Array, goal_mask: jax.Array, dyn: Dynamics, st: SolveSpec
) -> ValueResult:
    """Soft value iteration for one reward map and one goal (SPEC 2).

    Iterates ``V <- r + log sum_a exp(gamma E[V(s')])`` from ``V = NEG`` (``V(g) = 0``) until
    ``max |V_new - V| / max(1, |V|) < tol`` over reachable cells or ``max_iters`` sweeps; with
    a finite ``horizon`` exactly ``horizon`` sweeps (a differentiable ``fori_loop``).

    Args:
      reward: ``[H, W]`` reward ``r(s) = beta w . phi(s) - c``.
      goal_mask: ``[H, W]`` bool, true at the goal cell only.
      dyn: the grid's :class:`Dynamics`.
      st: static solver description (:meth:`GridMDP.static`).

    Returns:
      :class:`ValueResult`.
    """
    chex.assert_rank(reward, 2)
    chex.assert_equal_shape([reward, goal_mask])
    v0 = jnp.where(goal_mask, 0.0, NEG).astype(reward.dtype)

    if st.horizon is not None:
        v = jax.lax.fori_loop(
            0, st.horizon, lambda _, v: bellman(v, reward, goal_mask, dyn, st), v0
        )
        return ValueResult(v, jnp.array(True), jnp.array(st.horizon, jnp.int32))

    if st.slip == 0.0 and st.discount == 1.0:
        return soft_vi_scaled(reward, goal_mask, dyn, st)

    def cond(carry):
        _, delta, it = carry
        return (delta >= st.tol) & (it < st.max_iters)

    def body(carry):
        v, _, it = carry
        new = bellman(v, reward, goal_mask, dyn, st)
        reach = new > REACH
        rel = jnp.abs(new - v) / jnp.maximum(1.0, jnp.abs(new))
        delta = jnp.max(jnp.where(reach, rel, 0.0))
        return new, delta, it + 1

    init = (v0, jnp.array(jnp.inf, reward.dtype), jnp.array(0, jnp.int32))
    v, delta, it = jax.lax.while_loop(cond, body, init)
    return ValueResult(v, delta < st.tol, it)


SCALED_BLOCK = 16
"""Sweeps between re-centrings of the scaled solver."""

HARD_BLOCK = 4
"""Max-plus sweeps between convergence checks of the scaled solver's start."""


def soft_vi_scaled(reward, goal_mask, dyn: Dynamics, st: SolveSpec) -> ValueResult:
    r"""Soft value iteration for deterministic, undiscounted moves, in a re-centred exp domain.

    The same iterates as the log-domain sweep ``V <- r + logsumexp_a V(s + o_a)``, computed
    without an ``exp`` per cell and move. With ``Z = exp(V - L)`` for a reference ``L`` the
    sweep is linear (a Jacobi step of the soft Bellman system):

    .. math:: Z'(s) = \sum_a K_a(s) Z(s + o_a), \qquad K_a(s) = \exp(r(s) + L(s + o_a) - L(s)).

    1. ``L`` starts as the hard (max-plus) fixed point ``L(s) = r(s) + max_a L(s + o_a)``,
       found with max/add sweeps only (it also decides reachability).
    2. Blocks of :data:`SCALED_BLOCK` linear sweeps follow; after each block ``L <- L + log Z``
       (re-centring) and ``K`` is recomputed: one ``exp`` per cell and move per block.

    Starting from the hard fixed point, the soft iterates increase monotonically and each sweep
    changes ``V`` by at most ``log A``, so ``K <= A`` and ``Z <= A^block``: nothing overflows
    whatever the reward scale (very negative ``K`` exponents only underflow, harmlessly).
    """
    offs = st.offsets
    dtype = reward.dtype
    free = dyn.passable & ~goal_mask
    fixed = jnp.where(goal_mask, 0.0, NEG).astype(dtype)

    def hard_cond(carry):
        _, changed, it = carry
        return changed & (it < st.max_iters)

    def hard_sweep(lv):
        nb = neighbours(lv, offs, NEG)
        m = nb[0]
        for x in nb[1:]:
            m = jnp.maximum(m, x)
        return jnp.where(free, jnp.maximum(reward + m, NEG), fixed)

    def hard_body(carry):  # HARD_BLOCK sweeps per convergence check
        lv, _, it = carry
        for _ in range(HARD_BLOCK - 1):
            lv = hard_sweep(lv)
        new = hard_sweep(lv)
        return new, jnp.any(new != lv), it + HARD_BLOCK

    lv, changed, it_hard = jax.lax.while_loop(
        hard_cond, hard_body, (fixed, jnp.array(True), jnp.array(0, jnp.int32))
    )
    reach = lv > REACH
    active = free & reach
    goal_z = goal_mask.astype(dtype)

    def sweep(z, k):
        nz = neighbours(z, offs, 0.0)
        s = k[0] * nz[0]
        for ka, za in zip(k[1:], nz[1:], strict=True):
            s = s + ka * za
        return jnp.where(active, s, goal_z)

    def cond(carry):
        _, delta, it = carry
        return (delta >= st.tol) & (it < st.max_iters)

    def body(carry):
        lc, _, it = carry
        k = [jnp.exp(jnp.clip(reward + n - lc, -85.0, 85.0)) for n in neighbours(lc, offs, 0.0)]
        z = jnp.where(reach, 1.0, 0.0).astype(dtype)
        z = jax.lax.fori_loop(0, SCALED_BLOCK - 1, lambda _, z: sweep(z, k), z, unroll=5)
        z_last = sweep(z, k)
        safe = jnp.where(active, 1.0, 0.0)
        v_prev = jnp.log(jnp.where(active, z, 1.0))
        v_new = jnp.log(jnp.where(active, z_last, 1.0))
        new_lc = lc + v_new * safe
        rel = jnp.abs(v_new - v_prev) / jnp.maximum(1.0, jnp.abs(new_lc))
        delta = jnp.max(jnp.where(active, rel, 0.0))
        return new_lc, delta, it + SCALED_BLOCK

    lc0 = jnp.where(reach, lv, 0.0)
    init = (lc0, jnp.array(jnp.inf, dtype), it_hard)
    lc, delta, it = jax.lax.while_loop(cond, body, init)
    v = jnp.where(reach, lc, NEG)
    return ValueResult(v, (delta < st.tol) & ~changed, it)
