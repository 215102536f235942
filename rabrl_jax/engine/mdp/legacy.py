"""The soft value iteration of the engine before issue 10, kept selectable with
``SolverOptions(method="legacy")`` so that benchmarks compare old and new in one run.

It stops when the per-sweep change is below ``tol`` (which on long paths is not the error, §2
"Convergence") and caps at ``max_iters``. Do not use it for new work.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from rabrl_jax.engine.mdp.grid import NEG, REACH, Dynamics, SolveSpec
from rabrl_jax.engine.mdp.ops import ValueResult, bellman, neighbours

HARD_BLOCK = 4
"""Max-plus sweeps between convergence checks of the legacy scaled solver's start."""

LEGACY_BLOCK = 16
"""Sweeps between re-centrings of the legacy scaled solver."""


def legacy_soft_vi(reward, goal_mask, dyn: Dynamics, st: SolveSpec) -> ValueResult:
    """Log-space sweeps from ``V = NEG`` until ``max |V_new - V| / max(1, |V|) < tol``."""
    if st.slip == 0.0 and st.discount == 1.0:
        return legacy_soft_vi_scaled(reward, goal_mask, dyn, st)
    v0 = jnp.where(goal_mask, 0.0, NEG).astype(reward.dtype)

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
    zero = jnp.array(0, jnp.int32)
    return ValueResult(v, delta < st.tol, it, zero, delta)


def legacy_soft_vi_scaled(reward, goal_mask, dyn: Dynamics, st: SolveSpec) -> ValueResult:
    r"""Soft value iteration for deterministic, undiscounted moves, in a re-centred exp domain.

    The same iterates as the log-domain sweep ``V <- r + logsumexp_a V(s + o_a)``, computed
    without an ``exp`` per cell and move. With ``Z = exp(V - L)`` for a reference ``L`` the
    sweep is linear (a Jacobi step of the soft Bellman system):

    .. math:: Z'(s) = \sum_a K_a(s) Z(s + o_a), \qquad K_a(s) = \exp(r(s) + L(s + o_a) - L(s)).

    1. ``L`` starts as the hard (max-plus) fixed point ``L(s) = r(s) + max_a L(s + o_a)``,
       found with max/add sweeps only (it also decides reachability).
    2. Blocks of :data:`LEGACY_BLOCK` linear sweeps follow; after each block ``L <- L + log Z``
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
        z = jax.lax.fori_loop(0, LEGACY_BLOCK - 1, lambda _, z: sweep(z, k), z, unroll=5)
        z_last = sweep(z, k)
        safe = jnp.where(active, 1.0, 0.0)
        v_prev = jnp.log(jnp.where(active, z, 1.0))
        v_new = jnp.log(jnp.where(active, z_last, 1.0))
        new_lc = lc + v_new * safe
        rel = jnp.abs(v_new - v_prev) / jnp.maximum(1.0, jnp.abs(new_lc))
        delta = jnp.max(jnp.where(active, rel, 0.0))
        return new_lc, delta, it + LEGACY_BLOCK

    lc0 = jnp.where(reach, lv, 0.0)
    init = (lc0, jnp.array(jnp.inf, dtype), it_hard)
    lc, delta, it = jax.lax.while_loop(cond, body, init)
    v = jnp.where(reach, lc, NEG)
    return ValueResult(v, (delta < st.tol) & ~changed, it - it_hard, it_hard, delta)
