r"""Soft value iteration for one reward map and one goal (§2, "Convergence").

Every solver iterates the soft Bellman operator from ``V = -inf`` except ``V(g) = 0`` (or from a
warm start, §11.4), in blocks, and stops only when

1. every cell that can reach the goal (a breadth-first search on the move graph, which does not
   depend on the reward) has been reached by the soft iteration, and
2. the *estimated remaining error* is below ``tol`` on every reachable cell:

   .. math:: \widehat{|V - V^*|}(s) = \delta(s) \frac{\rho}{1 - \rho},

   with ``delta`` the change over two sweeps (one block for the line solver) and ``rho`` the
   contraction per two sweeps observed between the middle and the end of a block and between
   blocks (the larger of this block's and the previous block's estimates). Two sweeps, not one,
   because on bipartite move graphs (4-connected grids, corridors) a cell's value changes only
   every other sweep. A change within 8 ulps of the value itself is rounding, not progress, and
   is not amplified.

The cap follows the map: ``cap_factor`` times the longest shortest path in moves (from the
breadth-first search) plus :data:`~rabrl_jax.engine.mdp.grid.CAP_MARGIN`, unless
``max_iters`` fixes it.

Deterministic undiscounted moves use a linear domain: with ``Z = exp(V - L)`` for a reference
``L``, the soft Bellman equation is linear, ``Z(s) = sum_a K_a(s) Z(s + o_a)`` with ``K_a(s) =
exp(r(s) + L(s + o_a) - L(s))``: multiply-adds only, one ``exp`` per cell and move per block, when
``L <- L + log Z`` is re-centred on the reached cells (only while the frontier moves or ``Z``
drifts from 1, so that near the fixed point the rounding of ``L`` does not feed noise into
``K``). The mass starts at the goal only (``Z = 0`` elsewhere): the iterates are those of the
log-space iteration from ``-inf``, with no max-plus pass. Two schemes iterate it:

- ``"jacobi"``: blocks of :data:`SCALED_BLOCK` synchronous sweeps (the values travel one cell per
  sweep; best on open maps, where the error is contraction-limited);
- ``"line"``: blocks of a downward and an upward Gauss-Seidel scan over the rows, each row solved
  exactly (a tridiagonal M-matrix system, no pivoting needed): a corridor is solved in one scan
  and a maze in a few, where Jacobi needs as many sweeps as the path has cells.

Cells not reached yet carry a reference guessed from their reached neighbours (``r(s) + max_a
L(s + o_a)``) or, further out, from their distance to the goal, anchored on the band of cells
reached in the last block (so that the guess continues the values at the frontier). ``K``'s
exponent is clipped and ``Z`` is clamped at ``sqrt(max float)`` so that nothing overflows; while
either is active the iterates fall behind the exact ones (they stay below them and catch up) and
no convergence is declared (at the fixed point ``K_a(s) = pi(a | s) <= 1``).
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from rabrl_jax.engine.mdp import convergence, line, linear
from rabrl_jax.engine.mdp.grid import NEG, REACH, Dynamics, SolveSpec
from rabrl_jax.engine.mdp.legacy import legacy_soft_vi
from rabrl_jax.engine.mdp.ops import ValueResult, bellman, neighbours

SCALED_BLOCK = linear.SCALED_BLOCK
"""Sweeps per block of the Jacobi solver (:mod:`~rabrl_jax.engine.mdp.linear`)."""

LOG_BLOCK = 8
"""Sweeps per block of the log-space solver."""


def goal_reach(goal_mask: jax.Array, dyn: Dynamics, st: SolveSpec):
    """Breadth-first search from the goal on the move graph: ``(reachable [H, W] bool,
    distance [H, W] int32 in moves, longest shortest path int32)``. Independent of the reward,
    so under ``vmap`` over weight vectors it runs once."""
    offs = st.offsets

    def cond(c):
        return c[3]

    def body(c):
        reached, dist, k, _ = c
        nb = neighbours(reached, offs, False)
        hit = nb[0] & dyn.available[0]
        for a in range(1, len(offs)):
            hit = hit | (nb[a] & dyn.available[a])
        new = reached | (hit & dyn.passable)
        fresh = new & ~reached
        return new, jnp.where(fresh, k + 1, dist), k + 1, jnp.any(fresh)

    init = (goal_mask, jnp.zeros(goal_mask.shape, jnp.int32), jnp.array(0, jnp.int32), True)
    reached, dist, k, _ = jax.lax.while_loop(cond, body, init)
    return reached, dist, k - 1


def soft_value_iteration(
    reward: jax.Array,
    goal_mask: jax.Array,
    dyn: Dynamics,
    st: SolveSpec,
    init: jax.Array | None = None,
) -> ValueResult:
    """Soft value iteration for one reward map and one goal (§2).

    Iterates ``V <- r + log sum_a exp(gamma E[V(s')])`` from ``V = NEG`` (``V(g) = 0``), or from
    ``init``, until the estimated error is below ``tol`` on every reachable cell and every
    reachable cell has been reached (module docstring), or the cap; with a finite ``horizon``
    exactly ``horizon`` sweeps from ``NEG`` (a differentiable ``fori_loop``).

    Args:
      reward: ``[H, W]`` reward ``r(s) = beta w . phi(s) - c``.
      goal_mask: ``[H, W]`` bool, true at the goal cell only.
      dyn: the grid's :class:`Dynamics`.
      st: static solver description (:meth:`GridMDP.static`).
      init: optional ``[H, W]`` warm start (§11.4), e.g. the values of a nearby reward for
        the same goal; cells at or below ``REACH`` start unreached. Same fixed point, usually
        fewer sweeps. Ignored by ``method="legacy"`` and finite horizons.

    Returns:
      :class:`ValueResult`.
    """
    chex.assert_rank(reward, 2)
    chex.assert_equal_shape([reward, goal_mask])
    if st.horizon is not None:
        v0 = jnp.where(goal_mask, 0.0, NEG).astype(reward.dtype)
        v = jax.lax.fori_loop(
            0, st.horizon, lambda _, v: bellman(v, reward, goal_mask, dyn, st), v0
        )
        zero = jnp.array(0, jnp.int32)
        return ValueResult(
            v, jnp.array(True), jnp.array(st.horizon, jnp.int32), zero, jnp.zeros((), v.dtype)
        )
    if st.method == "legacy":
        return legacy_soft_vi(reward, goal_mask, dyn, st)
    reach_all, dist, d_max = goal_reach(goal_mask, dyn, st)
    cap = convergence.cap(st, d_max)
    if st.slip == 0.0 and st.discount == 1.0 and st.method == "line":
        return line.line_solve(reward, goal_mask, dyn, st, init, reach_all, dist, cap)
    if st.slip == 0.0 and st.discount == 1.0 and st.method in ("auto", "jacobi"):
        return linear.jacobi_solve(reward, goal_mask, dyn, st, init, reach_all, dist, cap)
    return _soft_vi_log(reward, goal_mask, dyn, st, init, reach_all, cap)


def _soft_vi_log(reward, goal_mask, dyn, st, init, reach_all, cap) -> ValueResult:
    """Log-space Jacobi sweeps (any slip and discount), :data:`LOG_BLOCK` per check."""
    dtype = reward.dtype
    free = dyn.passable & ~goal_mask
    v0, _ = convergence.start(init, reward, goal_mask, reach_all)

    def cond(c):
        return (c[2] >= st.tol) & (c[1] < cap)

    def body(c):
        v, it, _, m_prev, rho_prev = c
        for _ in range(LOG_BLOCK - 2):
            v = bellman(v, reward, goal_mask, dyn, st)
        va = v
        v = bellman(bellman(v, reward, goal_mask, dyn, st), reward, goal_mask, dyn, st)
        cells = free & (va > REACH)
        delta = jnp.where(cells, jnp.abs(v - va), 0.0)
        err, m, rho = convergence.estimate(delta, m_prev, rho_prev, LOG_BLOCK, v, cells, dtype)
        all_in = jnp.all((va > REACH) == reach_all)  # reached two sweeps ago: delta is known
        return v, it + LOG_BLOCK, jnp.where(all_in, err, jnp.inf), m, rho

    inf = jnp.array(jnp.inf, dtype)
    c0 = (v0, jnp.array(0, jnp.int32), inf, inf, jnp.array(0.0, dtype))
    v, it, err, _, _ = jax.lax.while_loop(cond, body, c0)
    return ValueResult(v, err < st.tol, it, jnp.array(0, jnp.int32), err)
