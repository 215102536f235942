"""The line Gauss-Seidel scan of ``rabrl_jax.engine.mdp.line``: one scan against a dense
numpy solve of the same block Gauss-Seidel step, and the overflow fallback."""

import jax.numpy as jnp
import numpy as np
import pytest

from rabrl_jax.engine.mdp import MOVES_4, MOVES_8
from rabrl_jax.engine.mdp.line import line_scan


def _reference_scan(z, k, active, goal_z, offs, reverse):
    """Row by row (in scan order), solve ``z_i = sum_a K_a z(. + o_a)`` exactly for row ``i``,
    with the rows already done this scan at their new values and the others at their old."""
    z = np.array(z, np.float64)
    H, W = z.shape
    order = range(H - 1, -1, -1) if reverse else range(H)
    for i in order:
        A = np.eye(W)
        b = np.zeros(W)
        for j in range(W):
            if not active[i, j]:
                b[j] = goal_z[i, j]
                continue
            for a, (dr, dc) in enumerate(offs):
                r, c = i + dr, j + dc
                if not (0 <= r < H and 0 <= c < W):
                    continue
                if dr == 0:
                    A[j, c] -= k[a][i, j]
                else:
                    b[j] += k[a][i, j] * z[r, c]
        z[i] = np.linalg.solve(A, b)
    return z


def _scan(z, k, active, goal_z, offs, zmax, reverse):
    """:func:`line_scan` on numpy inputs: ``(z, flag)`` as numpy."""
    got, flag = line_scan(
        jnp.asarray(z),
        [jnp.asarray(x) for x in k],
        jnp.asarray(active),
        jnp.asarray(goal_z),
        offs,
        zmax,
        reverse,
    )
    return np.asarray(got), bool(flag)


@pytest.mark.parametrize("offs", [MOVES_8, MOVES_4], ids=["8", "4"])
@pytest.mark.parametrize("reverse", [False, True])
def test_scan_solves_each_row_exactly(offs, reverse):
    rng = np.random.default_rng(0)
    H, W = 5, 7
    active = rng.random((H, W)) > 0.2
    goal_z = np.zeros((H, W))
    active[2, 3], goal_z[2, 3] = False, 1.0
    # multipliers with row sums below 1 (a contraction), zero off the grid
    k = [rng.random((H, W)) / len(offs) for _ in offs]
    z = rng.random((H, W))
    want = _reference_scan(z, k, active, goal_z, offs, reverse)
    got, flag = line_scan(
        jnp.asarray(z),
        [jnp.asarray(x) for x in k],
        jnp.asarray(active),
        jnp.asarray(goal_z),
        offs,
        1e150,
        reverse,
    )
    assert not bool(flag)
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-12, atol=1e-14)


def test_overflowing_row_falls_back_and_is_flagged():
    """A row whose solve overflows (float32, huge multipliers) takes the point update, clamped,
    and the scan says so (the solver then declares no convergence for that block)."""
    H, W = 2, 6
    active = np.ones((H, W), bool)
    goal_z = np.zeros((H, W), np.float32)
    active[0, 0], goal_z[0, 0] = False, 1.0
    k = [np.full((H, W), 3e18, np.float32) for _ in MOVES_8]
    z = np.ones((H, W), np.float32)
    zmax = float(np.sqrt(np.finfo(np.float32).max))
    got, flag = line_scan(
        jnp.asarray(z),
        [jnp.asarray(x) for x in k],
        jnp.asarray(active),
        jnp.asarray(goal_z),
        MOVES_8,
        zmax,
        False,
    )
    got = np.asarray(got)
    assert bool(flag)
    assert np.all(np.isfinite(got)) and np.all(got >= 0) and np.all(got <= zmax)
    assert got[0, 0] == 1.0
