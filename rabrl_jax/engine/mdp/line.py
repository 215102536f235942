"""Line Gauss-Seidel soft value iteration for mazes and corridors (§2; the scheme is described in
:mod:`~rabrl_jax.engine.mdp.solver`): blocks of a downward and an upward scan over the rows,
each row solved exactly in the linear domain of :mod:`~rabrl_jax.engine.mdp.linear`."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from rabrl_jax.engine.mdp import convergence, linear
from rabrl_jax.engine.mdp.spec import NEG, REACH, Dynamics, ValueResult, solve_tol


def _shift_row(x, dc: int):
    """``y[..., j] = x[..., j + dc]``, zero outside the row; ``dc`` in ``{-1, 0, 1}``."""
    if dc == 0:
        return x
    pad = [(0, 0)] * (x.ndim - 1) + [(1, 1)]
    xp = jnp.pad(x, pad)
    w = x.shape[-1]
    return jax.lax.slice_in_dim(xp, 1 + dc, 1 + dc + w, axis=x.ndim - 1)


def line_scan(z, k, active, goal_z, offs, zmax, reverse: bool):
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


def _transposed(dyn: Dynamics, st):
    t = jnp.transpose
    dyn_t = Dynamics(
        features=jnp.swapaxes(dyn.features, 0, 1),
        passable=t(dyn.passable),
        available=jnp.swapaxes(dyn.available, 1, 2),
        num_available=t(dyn.num_available),
    )
    return dyn_t, st._replace(offsets=tuple((dc, dr) for dr, dc in st.offsets))


def line_solve(reward, goal_mask, dyn, st, init, reach_all, dist, cap) -> ValueResult:
    """Line Gauss-Seidel in the linear domain for deterministic undiscounted moves on maps with
    long paths (mazes, corridors): blocks of a downward and an upward scan of exact row solves
    (:func:`line_scan`), with the references, re-centring and error estimate of the Jacobi
    solver; ``num_iters`` counts scans (each updates every cell once). A map taller than wide is
    solved transposed, so that the rows are the long lines."""
    H, W = reward.shape
    if H > W:
        t = jnp.transpose
        dyn_t, st_t = _transposed(dyn, st)
        init_t = None if init is None else t(init)
        args = (t(reward), t(goal_mask), dyn_t, st_t, init_t, t(reach_all), t(dist), cap)
        res = line_solve(*args)
        return res._replace(values=t(res.values))
    offs = st.offsets
    dtype = reward.dtype
    lin = linear.setup(reward, goal_mask, dyn, reach_all, offs)

    def cond(c):
        return (c[5] >= solve_tol(st)) & (c[4] < cap)

    def body(c):
        L, z, reached, band, it, _, m_prev, rho_prev, v_prev = c
        ref, k, clipped = linear.kernels(lin, L, band, reached, reward, reach_all, dist, dyn, st)
        z, f1 = line_scan(z, k, lin.active, lin.goal_z, offs, lin.zmax, reverse=False)
        z, f2 = line_scan(z, k, lin.active, lin.goal_z, offs, lin.zmax, reverse=True)
        clipped = clipped | f1 | f2
        all_in = jnp.all(((v_prev > REACH) | goal_mask) == reach_all) & ~clipped
        L, z, reached, band, value = linear.recentre(
            lin, L, z, ref, reached, band, clipped, goal_mask
        )
        # the change over one block (two scans), against the values after the previous block
        cells = lin.free & (value > REACH) & (v_prev > REACH)
        delta = jnp.where(cells, jnp.abs(value - v_prev), 0.0)
        err, m, rho = convergence.estimate(delta, m_prev, rho_prev, 2, value, cells, dtype)
        return L, z, reached, band, it + 2, jnp.where(all_in, err, jnp.inf), m, rho, value

    L0, z0, reached0 = linear.start_state(init, reward, goal_mask, reach_all, lin)
    inf = jnp.array(jnp.inf, dtype)
    zero = jnp.array(0, jnp.int32)
    v_start = jnp.where(reached0 & lin.free, L0, NEG)
    c0 = (L0, z0, reached0, reached0, zero, inf, inf, jnp.array(0.0, dtype), v_start)
    L, z, reached, _, it, err, _, _, _ = jax.lax.while_loop(cond, body, c0)
    return ValueResult(linear.final_values(L, z, reached), err < solve_tol(st), it, err)
