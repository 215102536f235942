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

import math

import chex
import jax
import jax.numpy as jnp

from rabrl_jax.engine.mdp.grid import CAP_MARGIN, NEG, REACH, Dynamics, SolveSpec
from rabrl_jax.engine.mdp.legacy import legacy_soft_vi
from rabrl_jax.engine.mdp.ops import ValueResult, bellman, neighbours

SCALED_BLOCK = 32
"""Sweeps per block (between re-centrings and convergence checks) of the Jacobi solver."""

LOG_BLOCK = 8
"""Sweeps per block of the log-space solver."""

RECENTRE_AT = 1.0
"""Re-centre the linear solver's reference when some ``|log Z|`` exceeds this."""

ROUNDING_FLOOR = 8.0
"""Changes over two sweeps below this many ulps of the value are rounding, not progress."""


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


def _cap(st: SolveSpec, d_max):
    if st.cap_factor > 0.0:
        return (st.cap_factor * d_max.astype(jnp.float32)).astype(jnp.int32) + CAP_MARGIN
    return jnp.array(st.max_iters, jnp.int32)


def _estimate(delta, m_prev, rho_prev, block: int, values, cells, dtype, m_mid=None):
    """Error estimate after a block: ``(relative error, max delta, rho)`` (module docstring).

    ``rho`` (per two sweeps) comes from the ratio of ``max delta`` to that of the previous
    block (``block`` sweeps apart) and, when ``m_mid`` is given, to that of the middle of this
    block (``block / 2`` sweeps apart), whichever is larger; the larger of this estimate and the
    previous block's is used.
    """
    eps = float(jnp.finfo(dtype).eps)
    m = jnp.max(jnp.where(cells, delta, 0.0))
    known = jnp.isfinite(m_prev) & (m_prev > 0)
    ratio = jnp.where(known, m / jnp.where(known, m_prev, 1.0), 1.0)
    rho_now = jnp.minimum(ratio, 1.0) ** (2.0 / block)
    if m_mid is not None:
        mid = jnp.isfinite(m_mid) & (m_mid > 0)
        rho_in = jnp.minimum(jnp.where(mid, m / jnp.where(mid, m_mid, 1.0), 1.0), 1.0) ** (
            4.0 / block
        )
        rho_now = jnp.where(known & mid, jnp.maximum(rho_now, rho_in), jnp.where(mid, rho_in, 1.0))
        known = known | mid
    rho = jnp.maximum(rho_now, rho_prev)
    amp = jnp.where(rho < 1.0, rho / jnp.maximum(1.0 - rho, 1e-30), jnp.inf)
    scale = jnp.maximum(1.0, jnp.abs(values))
    # a change within a few ulps of the value itself is rounding, not progress (it does not
    # contract, so amplifying it would only stall the test on long paths in float32)
    noise = delta <= ROUNDING_FLOOR * eps * scale
    err = jnp.where(noise, delta, delta * amp) / scale
    err = jnp.where(m <= ROUNDING_FLOOR * eps, 0.0, err)
    # an unknown ratio blocks this block only, not the next one's estimate
    return jnp.max(jnp.where(cells, err, 0.0)), m, jnp.where(known, rho_now, 0.0)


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
    cap = _cap(st, d_max)
    if st.slip == 0.0 and st.discount == 1.0 and st.method == "line":
        return _soft_vi_line(reward, goal_mask, dyn, st, init, reach_all, dist, cap)
    if st.slip == 0.0 and st.discount == 1.0 and st.method in ("auto", "jacobi"):
        return _soft_vi_linear(reward, goal_mask, dyn, st, init, reach_all, dist, cap)
    return _soft_vi_log(reward, goal_mask, dyn, st, init, reach_all, cap)


def _start(init, reward, goal_mask, reach_all):
    """``(values, reached)`` at the start: ``NEG`` except the goal, or the warm start."""
    v0 = jnp.where(goal_mask, 0.0, NEG).astype(reward.dtype)
    if init is None:
        return v0, goal_mask
    warm = reach_all & (init > REACH) & ~goal_mask
    return jnp.where(warm, init.astype(reward.dtype), v0), warm | goal_mask


def _soft_vi_log(reward, goal_mask, dyn, st, init, reach_all, cap) -> ValueResult:
    """Log-space Jacobi sweeps (any slip and discount), :data:`LOG_BLOCK` per check."""
    dtype = reward.dtype
    free = dyn.passable & ~goal_mask
    v0, _ = _start(init, reward, goal_mask, reach_all)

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
        err, m, rho = _estimate(delta, m_prev, rho_prev, LOG_BLOCK, v, cells, dtype)
        all_in = jnp.all((va > REACH) == reach_all)  # reached two sweeps ago: delta is known
        return v, it + LOG_BLOCK, jnp.where(all_in, err, jnp.inf), m, rho

    inf = jnp.array(jnp.inf, dtype)
    c0 = (v0, jnp.array(0, jnp.int32), inf, inf, jnp.array(0.0, dtype))
    v, it, err, _, _ = jax.lax.while_loop(cond, body, c0)
    return ValueResult(v, err < st.tol, it, jnp.array(0, jnp.int32), err)


def _references(L, anchor, reward, reach_all, dist, kappa, dyn, st):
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


def _pad_even(reward, goal_mask, dyn: Dynamics, init, reach_all, dist):
    """Pad the grid to even sizes with impassable cells (for the four-colour layout)."""
    H, W = reward.shape
    pad = ((0, H % 2), (0, W % 2))
    if pad == ((0, 0), (0, 0)):
        return reward, goal_mask, dyn, init, reach_all, dist
    dyn = Dynamics(
        features=jnp.pad(dyn.features, pad + ((0, 0),)),
        passable=jnp.pad(dyn.passable, pad),
        available=jnp.pad(dyn.available, ((0, 0),) + pad),
        num_available=jnp.pad(dyn.num_available, pad),
    )
    init = None if init is None else jnp.pad(init, pad, constant_values=NEG)
    return (
        jnp.pad(reward, pad),
        jnp.pad(goal_mask, pad),
        dyn,
        init,
        jnp.pad(reach_all, pad),
        jnp.pad(dist, pad),
    )


def _soft_vi_linear(reward, goal_mask, dyn, st, init, reach_all, dist, cap) -> ValueResult:
    """Linear-domain Gauss-Seidel sweeps for deterministic undiscounted moves (module
    docstring), on the four-colour layout of :mod:`~rabrl_jax.engine.mdp.colours`."""
    H, W = reward.shape
    reward, goal_mask, dyn, init, reach_all, dist = _pad_even(
        reward, goal_mask, dyn, init, reach_all, dist
    )
    offs = st.offsets
    dtype = reward.dtype
    free = dyn.passable & ~goal_mask
    active = free & reach_all
    goal_z = goal_mask.astype(dtype)
    big = math.log(float(jnp.finfo(dtype).max))
    zmax = math.exp(big / 2)  # the iterate is clamped here ...
    kmax = big / 2 - math.log(len(offs)) - 1.0  # ... so that A e^kmax zmax < max
    # cost per move of the far guess: the mid-range of -r (max/min only, no float sum, so that
    # the result does not depend on how XLA tiles a reduction for a given batch size)
    hi = jnp.max(jnp.where(active, reward, -jnp.inf))
    lo = jnp.min(jnp.where(active, reward, jnp.inf))
    kappa = jnp.where(jnp.isfinite(hi) & jnp.isfinite(lo), jnp.maximum(-(hi + lo) / 2, 0.0), 0.0)
    v0, reached0 = _start(init, reward, goal_mask, reach_all)

    def sweep(z, k):
        nz = neighbours(z, offs, 0.0)
        s = k[0] * nz[0]
        for ka, za in zip(k[1:], nz[1:], strict=True):
            s = s + ka * za
        return jnp.where(active, jnp.minimum(s, zmax), goal_z)

    def cond(c):
        return (c[5] >= st.tol) & (c[4] < cap)

    def body(c):
        L, z, reached, band, it, _, m_prev, rho_prev = c
        ref = _references(L, (band, reached), reward, reach_all, dist, kappa, dyn, st)
        expo = [reward + n - ref for n in neighbours(ref, offs, NEG)]
        k = [jnp.exp(jnp.minimum(x, kmax)) for x in expo]
        # a clipped exponent or a clamped iterate makes this block's operator differ from the
        # soft Bellman operator: no convergence is declared then (at the fixed point, K <= 1)
        over = expo[0] > kmax
        for x in expo[1:]:
            over = over | (x > kmax)
        half = SCALED_BLOCK // 2
        zm = jax.lax.fori_loop(0, half - 2, lambda _, z: sweep(z, k), z, unroll=7)
        zb = sweep(sweep(zm, k), k)
        za = jax.lax.fori_loop(0, half - 2, lambda _, z: sweep(z, k), zb, unroll=7)
        z = sweep(sweep(za, k), k)
        mid = free & (zm > 0) & (zb > 0)
        d_mid = jnp.abs(jnp.log(jnp.where(mid, zb, 1.0)) - jnp.log(jnp.where(mid, zm, 1.0)))
        m_mid = jnp.max(jnp.where(mid, d_mid, 0.0))
        clipped = jnp.any(active & (over | (z >= zmax) | (za >= zmax)))
        got = z > 0
        new_reached = reached | (got & reach_all)
        log_z = jnp.log(jnp.where(got, z, 1.0))
        value = ref + log_z
        cells = free & (za > 0) & got
        delta = jnp.where(cells, jnp.abs(log_z - jnp.log(jnp.where(cells, za, 1.0))), 0.0)
        err, m, rho = _estimate(delta, m_prev, rho_prev, SCALED_BLOCK, value, cells, dtype, m_mid)
        all_in = jnp.all(((za > 0) | goal_mask) == reach_all) & ~clipped  # reached 2 sweeps ago
        # re-centre (L <- L + log Z, Z <- 1) while the frontier moves or Z drifts from 1; near
        # the fixed point L stays put, so that its rounding does not feed noise into K
        drift = jnp.max(jnp.where(got & free, jnp.abs(log_z), 0.0))
        fresh = got & ~reached
        recentre = jnp.any(fresh) | clipped | (drift > RECENTRE_AT)
        keep = got & free
        new_L = jnp.where(keep, jnp.where(recentre, value, ref), jnp.where(goal_mask, 0.0, L))
        new_z = jnp.where(keep, jnp.where(recentre, 1.0, z), goal_z).astype(dtype)
        new_band = jnp.where(jnp.any(fresh), fresh, band)
        err = jnp.where(all_in, err, jnp.inf)
        return new_L, new_z, new_reached, new_band, it + SCALED_BLOCK, err, m, rho

    inf = jnp.array(jnp.inf, dtype)
    z0 = jnp.where(reached0 & free, 1.0, goal_z).astype(dtype)
    zero = jnp.array(0, jnp.int32)
    c0 = (v0, z0, reached0, reached0, zero, inf, inf, jnp.array(0.0, dtype))
    L, z, reached, _, it, err, _, _ = jax.lax.while_loop(cond, body, c0)
    v = jnp.where(reached, L + jnp.log(jnp.where(z > 0, z, 1.0)), NEG)[:H, :W]
    return ValueResult(v, err < st.tol, it, jnp.array(0, jnp.int32), err)


def _shift_row(x, dc: int):
    """``y[..., j] = x[..., j + dc]``, zero outside the row; ``dc`` in ``{-1, 0, 1}``."""
    if dc == 0:
        return x
    pad = [(0, 0)] * (x.ndim - 1) + [(1, 1)]
    xp = jnp.pad(x, pad)
    w = x.shape[-1]
    return jax.lax.slice_in_dim(xp, 1 + dc, 1 + dc + w, axis=x.ndim - 1)


def _line_scan(z, k, active, goal_z, offs, zmax, reverse: bool):
    """One line Gauss-Seidel scan: the rows in order (top to bottom, or bottom to top), each row
    solved exactly (a tridiagonal system along the row) from the new values of the row before
    it and the old values of the row after it.

    Row ``i``: ``z(i, j) - K_l z(i, j-1) - K_r z(i, j+1) = sum_{a: dr != 0} K_a z(i + dr, j + dc)``.
    The row matrix is a nonsingular M-matrix whenever the soft values exist (its spectrum does
    not depend on the reference), so the solve needs no pivoting and its solution is
    nonnegative; a row whose solve is not (overflow) takes the point Jacobi update instead and
    is reported, like a clamped one, in the returned flag.

    Returns:
      ``(z [H, W], flag)``, ``flag`` true when some row was clamped or fell back.
    """
    H, W = z.shape
    left, right = offs.index((0, -1)), offs.index((0, 1))
    behind = 1 if reverse else -1  # the row already updated in this scan is at i + behind
    vertical = [(a, dr, dc) for a, (dr, dc) in enumerate(offs) if dr != 0]
    zero = jnp.zeros((1, W), z.dtype)
    ahead = jnp.concatenate([zero, z[:-1]]) if reverse else jnp.concatenate([z[1:], zero])
    ks = jnp.stack(k, axis=1)  # [H, A, W]
    dl = jnp.where(active, -k[left], 0.0)
    du = jnp.where(active, -k[right], 0.0)
    ones = jnp.ones((W,), z.dtype)

    def step(prev, x):
        ka, old_ahead, old_row, act, gz, lo, up = x
        b = jnp.zeros((W,), z.dtype)
        for a, dr, dc in vertical:
            b = b + ka[a] * _shift_row(prev if dr == behind else old_ahead, dc)
        rhs = jnp.where(act, b, gz)
        sol = jax.lax.linalg.tridiagonal_solve(lo, ones, up, rhs[:, None])[:, 0]
        point = jnp.where(
            act, ka[left] * _shift_row(old_row, -1) + ka[right] * _shift_row(old_row, 1) + b, gz
        )
        ok = jnp.all(jnp.isfinite(sol) & (sol >= 0.0))
        row = jnp.where(ok, sol, point)
        flag = ~ok | jnp.any(act & (row >= zmax))
        row = jnp.where(act, jnp.minimum(row, zmax), gz)
        return row, (row, flag)

    xs = (ks, ahead, z, active, goal_z, dl, du)
    _, (rows, flags) = jax.lax.scan(step, jnp.zeros((W,), z.dtype), xs, reverse=reverse)
    return rows, jnp.any(flags)


def _soft_vi_line(reward, goal_mask, dyn, st, init, reach_all, dist, cap) -> ValueResult:
    """Line Gauss-Seidel in the linear domain for deterministic undiscounted moves on maps with
    long paths (mazes, corridors): blocks of a downward and an upward scan of exact row solves
    (:func:`_line_scan`), with the references, re-centring and error estimate of the
    linear Jacobi solver; ``num_iters`` counts scans (each updates every cell once). A map
    taller than wide is solved transposed, so that the rows are the long lines."""
    H, W = reward.shape
    if H > W:
        t = jnp.transpose
        dyn_t = Dynamics(
            features=jnp.swapaxes(dyn.features, 0, 1),
            passable=t(dyn.passable),
            available=jnp.swapaxes(dyn.available, 1, 2),
            num_available=t(dyn.num_available),
        )
        st_t = st._replace(offsets=tuple((dc, dr) for dr, dc in st.offsets))
        res = _soft_vi_line(
            t(reward),
            t(goal_mask),
            dyn_t,
            st_t,
            None if init is None else t(init),
            t(reach_all),
            t(dist),
            cap,
        )
        return res._replace(values=t(res.values))
    offs = st.offsets
    dtype = reward.dtype
    free = dyn.passable & ~goal_mask
    active = free & reach_all
    goal_z = goal_mask.astype(dtype)
    big = math.log(float(jnp.finfo(dtype).max))
    zmax = math.exp(big / 2)
    kmax = big / 2 - math.log(len(offs)) - 1.0
    hi = jnp.max(jnp.where(active, reward, -jnp.inf))
    lo = jnp.min(jnp.where(active, reward, jnp.inf))
    kappa = jnp.where(jnp.isfinite(hi) & jnp.isfinite(lo), jnp.maximum(-(hi + lo) / 2, 0.0), 0.0)
    v0, reached0 = _start(init, reward, goal_mask, reach_all)

    def cond(c):
        return (c[5] >= st.tol) & (c[4] < cap)

    def body(c):
        L, z, reached, band, it, _, m_prev, rho_prev, v_prev = c
        ref = _references(L, (band, reached), reward, reach_all, dist, kappa, dyn, st)
        expo = [reward + n - ref for n in neighbours(ref, offs, NEG)]
        k = [jnp.exp(jnp.minimum(x, kmax)) for x in expo]
        over = expo[0] > kmax
        for x in expo[1:]:
            over = over | (x > kmax)
        z, f1 = _line_scan(z, k, active, goal_z, offs, zmax, reverse=False)
        z, f2 = _line_scan(z, k, active, goal_z, offs, zmax, reverse=True)
        clipped = jnp.any(active & over) | f1 | f2
        got = z > 0
        new_reached = reached | (got & reach_all)
        log_z = jnp.log(jnp.where(got, z, 1.0))
        value = jnp.where(got, ref + log_z, NEG)
        # change over one block (two scans), against the values after the previous block
        cells = free & got & (v_prev > REACH)
        delta = jnp.where(cells, jnp.abs(value - v_prev), 0.0)
        err, m, rho = _estimate(delta, m_prev, rho_prev, 2, value, cells, dtype)
        all_in = jnp.all(((v_prev > REACH) | goal_mask) == reach_all) & ~clipped
        drift = jnp.max(jnp.where(got & free, jnp.abs(log_z), 0.0))
        fresh = got & ~reached
        recentre = jnp.any(fresh) | clipped | (drift > RECENTRE_AT)
        keep = got & free
        new_L = jnp.where(keep, jnp.where(recentre, value, ref), jnp.where(goal_mask, 0.0, L))
        new_z = jnp.where(keep, jnp.where(recentre, 1.0, z), goal_z).astype(dtype)
        new_band = jnp.where(jnp.any(fresh), fresh, band)
        err = jnp.where(all_in, err, jnp.inf)
        return new_L, new_z, new_reached, new_band, it + 2, err, m, rho, value

    inf = jnp.array(jnp.inf, dtype)
    z0 = jnp.where(reached0 & free, 1.0, goal_z).astype(dtype)
    zero = jnp.array(0, jnp.int32)
    v_start = jnp.where(reached0 & free, v0, NEG)
    c0 = (v0, z0, reached0, reached0, zero, inf, inf, jnp.array(0.0, dtype), v_start)
    L, z, reached, _, it, err, _, _, _ = jax.lax.while_loop(cond, body, c0)
    v = jnp.where(reached, L + jnp.log(jnp.where(z > 0, z, 1.0)), NEG)
    return ValueResult(v, err < st.tol, it, jnp.array(0, jnp.int32), err)
