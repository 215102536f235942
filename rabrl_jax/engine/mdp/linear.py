"""The linear domain of soft value iteration for deterministic undiscounted moves, and the Jacobi
solver in it (§2; the scheme is described in :mod:`~rabrl_jax.engine.mdp.solver`).

With ``Z = exp(V - L)`` for a reference ``L`` the soft Bellman equation is linear, ``Z(s) = sum_a
K_a(s) Z(s + o_a)`` with ``K_a(s) = exp(r(s) + L(s + o_a) - L(s))``. :func:`setup`,
:func:`kernels` and :func:`recentre` are shared with the line solver (:mod:`.line`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from rabrl_jax.engine.mdp import convergence
from rabrl_jax.engine.mdp.bellman import neighbours
from rabrl_jax.engine.mdp.spec import NEG, REACH, ValueResult, solve_tol

SCALED_BLOCK = 32
"""Sweeps per block (between re-centrings and convergence checks) of the Jacobi solver."""

UNROLL = 7
"""Sweeps unrolled per iteration of the Jacobi block's inner loops (compile time grows with it;
``benchmarks/bench_latency.py --blocks`` measures both)."""

RECENTRE_AT = 1.0
"""Re-centre the reference when some ``|log Z|`` exceeds this."""


class Linear(NamedTuple):
    """What every block of a linear-domain solve needs (fixed for the solve).

    Attributes:
      free: ``[H, W]`` passable cells other than the goal.
      active: ``[H, W]`` free cells that can reach the goal (updated by the sweeps).
      goal_z: ``[H, W]`` the fixed ``Z`` of the cells not updated (1 at the goal).
      zmax: the iterate is clamped here (``sqrt(max float)``) ...
      kmax: ... and ``K``'s exponent clipped here, so that ``A e^kmax zmax < max float``.
      kappa: cost per move of the far guess: the mid-range of ``-r`` (max/min only, no float
        sum, so that the result does not depend on how XLA tiles a reduction).
    """

    free: jax.Array
    active: jax.Array
    goal_z: jax.Array
    zmax: float
    kmax: float
    kappa: jax.Array


def setup(reward, goal_mask, dyn, reach_all, offsets) -> Linear:
    """:class:`Linear` for one reward map and goal."""
    dtype = reward.dtype
    free = dyn.passable & ~goal_mask
    active = free & reach_all
    big = math.log(float(jnp.finfo(dtype).max))
    hi = jnp.max(jnp.where(active, reward, -jnp.inf))
    lo = jnp.min(jnp.where(active, reward, jnp.inf))
    kappa = jnp.where(jnp.isfinite(hi) & jnp.isfinite(lo), jnp.maximum(-(hi + lo) / 2, 0.0), 0.0)
    return Linear(
        free,
        active,
        goal_mask.astype(dtype),
        math.exp(big / 2),
        big / 2 - math.log(len(offsets)) - 1.0,
        kappa,
    )


def references(L, anchor, reward, reach_all, dist, kappa, dyn, st):
    """Reference ``L`` for every reachable cell: the re-centred values on reached cells,
    ``r(s) + max_a L(s + o_a)`` next to them, ``-kappa d(s) + drift`` further out, with the
    drift taken on the ``anchor`` cells (the band reached last, so that the guess continues the
    values at the frontier rather than those near the goal)."""
    reached = anchor[1]
    nb = neighbours(jnp.where(reached, L, NEG), st.offsets, NEG)
    m = jnp.where(dyn.available[0], nb[0], NEG)
    for a in range(1, len(st.offsets)):
        m = jnp.maximum(m, jnp.where(dyn.available[a], nb[a], NEG))
    far = -kappa * dist.astype(L.dtype)
    off = L - far
    band = anchor[0]
    hi = jnp.max(jnp.where(band, off, -jnp.inf))
    lo = jnp.min(jnp.where(band, off, jnp.inf))
    drift = jnp.where(jnp.isfinite(hi) & jnp.isfinite(lo), (hi + lo) / 2, 0.0)
    guess = jnp.where(m > REACH, reward + m, far + drift)
    return jnp.where(reached, L, jnp.where(reach_all, guess, NEG))


def kernels(lin: Linear, L, band, reached, reward, reach_all, dist, dyn, st):
    """``(reference [H, W], K: A arrays [H, W], clipped)`` for a block: ``clipped`` when some
    active cell's exponent was clipped (the block's operator is then not the soft Bellman one,
    and no convergence may be declared; at the fixed point ``K_a(s) = pi(a | s) <= 1``)."""
    ref = references(L, (band, reached), reward, reach_all, dist, lin.kappa, dyn, st)
    expo = [reward + n - ref for n in neighbours(ref, st.offsets, NEG)]
    k = [jnp.exp(jnp.minimum(x, lin.kmax)) for x in expo]
    over = expo[0] > lin.kmax
    for x in expo[1:]:
        over = over | (x > lin.kmax)
    return ref, k, jnp.any(over & lin.active)


def recentre(lin: Linear, L, z, ref, reached, band, clipped, goal_mask, log_z=None):
    """After a block: ``(L, Z, reached, band, value)``. ``L <- L + log Z``, ``Z <- 1`` while the
    frontier moves, a clip was active or ``Z`` drifts from 1; near the fixed point ``L`` stays put,
    so that its rounding does not feed noise into ``K``. ``band`` becomes the cells reached in
    this block (the anchor of the far guesses), if any; ``value`` is ``L + log Z`` (``NEG`` where
    ``Z = 0``)."""
    got = z > 0
    if log_z is None:
        log_z = jnp.log(jnp.where(got, z, 1.0))
    value = jnp.where(got, ref + log_z, NEG)
    drift = jnp.max(jnp.where(got & lin.free, jnp.abs(log_z), 0.0))
    fresh = got & ~reached
    again = jnp.any(fresh) | clipped | (drift > RECENTRE_AT)
    keep = got & lin.free
    new_L = jnp.where(keep, jnp.where(again, value, ref), jnp.where(goal_mask, 0.0, L))
    new_z = jnp.where(keep, jnp.where(again, 1.0, z), lin.goal_z).astype(z.dtype)
    new_band = jnp.where(jnp.any(fresh), fresh, band)
    return new_L, new_z, reached | (got & (lin.active | goal_mask)), new_band, value


def max_log_ratio(a, b, cells):
    r"""``max |log a - log b|`` over ``cells`` (0 where there are none), as
    :math:`\log \max(\max a / b, \max b / a)`: two divisions per cell and two logarithms
    in all instead of two logarithms per cell (a ``log`` costs several divisions)."""
    q = jnp.where(cells, a / jnp.where(cells, b, 1.0), 1.0)
    hi = jnp.maximum(jnp.max(q), 1.0 / jnp.min(q))
    return jnp.log(hi)


def final_values(L, z, reached):
    """The values ``L + log Z`` on the reached cells, ``NEG`` elsewhere."""
    return jnp.where(reached, L + jnp.log(jnp.where(z > 0, z, 1.0)), NEG)


def start_state(init, reward, goal_mask, reach_all, lin: Linear):
    """``(L, Z, reached)`` at the start: the goal's mass alone, or the warm start."""
    v0, reached0 = convergence.start(init, reward, goal_mask, reach_all)
    z0 = jnp.where(reached0 & lin.free, 1.0, lin.goal_z).astype(reward.dtype)
    return v0, z0, reached0


def jacobi_solve(reward, goal_mask, dyn, st, init, reach_all, dist, cap) -> ValueResult:
    """Linear-domain Jacobi sweeps, :data:`SCALED_BLOCK` per block, for deterministic undiscounted
    moves (:mod:`~rabrl_jax.engine.mdp.solver`)."""
    offs = st.offsets
    dtype = reward.dtype
    lin = setup(reward, goal_mask, dyn, reach_all, offs)

    H, W = reward.shape

    def sweep(zp, k):
        """``Z <- min(sum_a K_a Z(s + o_a), zmax)`` on the active cells, the goal's 1 and 0
        elsewhere, on ``Z`` padded with a ring of zeros (``[H + 2, W + 2]``: the neighbours are
        plain slices, with no bounds test per cell) and ``K`` zero off the active cells (so
        the goal's 1 is added, not selected: the same numbers, fewer operations per cell)."""
        nz = [jax.lax.slice(zp, (1 + dr, 1 + dc), (1 + dr + H, 1 + dc + W)) for dr, dc in offs]
        s = k[0] * nz[0]
        for ka, za in zip(k[1:], nz[1:], strict=True):
            s = s + ka * za
        return jnp.pad(jnp.minimum(s, lin.zmax) + lin.goal_z, 1)

    def cond(c):
        return (c[5] >= solve_tol(st)) & (c[4] < cap)

    def body(c):
        L, z, reached, band, it, _, m_prev, rho_prev = c
        ref, k, clipped = kernels(lin, L, band, reached, reward, reach_all, dist, dyn, st)
        k = [jnp.where(lin.active, ka, 0.0) for ka in k]
        half = SCALED_BLOCK // 2
        zp = jnp.pad(z, 1)
        zm = jax.lax.fori_loop(0, half - 2, lambda _, z: sweep(z, k), zp, unroll=UNROLL)
        zb = sweep(sweep(zm, k), k)
        za = jax.lax.fori_loop(0, half - 2, lambda _, z: sweep(z, k), zb, unroll=UNROLL)
        z = sweep(sweep(za, k), k)
        zm, zb, za, z = (x[1:-1, 1:-1] for x in (zm, zb, za, z))
        # changes over two sweeps in the middle and at the end of the block (rho within it)
        m_mid = max_log_ratio(zb, zm, lin.free & (zm > 0) & (zb > 0))
        clipped = clipped | jnp.any(lin.active & ((z >= lin.zmax) | (za >= lin.zmax)))
        cells = lin.free & (za > 0) & (z > 0)
        log_z = jnp.log(jnp.where(z > 0, z, 1.0))  # one logarithm per cell, shared
        delta = jnp.where(cells, jnp.abs(log_z - jnp.log(jnp.where(cells, za, 1.0))), 0.0)
        all_in = jnp.all(((za > 0) | goal_mask) == reach_all) & ~clipped  # reached 2 sweeps ago
        L, z, reached, band, value = recentre(
            lin, L, z, ref, reached, band, clipped, goal_mask, log_z
        )
        err, m, rho = convergence.estimate(
            delta, m_prev, rho_prev, SCALED_BLOCK, value, cells, dtype, m_mid
        )
        return L, z, reached, band, it + SCALED_BLOCK, jnp.where(all_in, err, jnp.inf), m, rho

    L0, z0, reached0 = start_state(init, reward, goal_mask, reach_all, lin)
    inf = jnp.array(jnp.inf, dtype)
    zero = jnp.array(0, jnp.int32)
    c0 = (L0, z0, reached0, reached0, zero, inf, inf, jnp.array(0.0, dtype))
    L, z, reached, _, it, err, _, _ = jax.lax.while_loop(cond, body, c0)
    return ValueResult(final_values(L, z, reached), err < solve_tol(st), it, err)
