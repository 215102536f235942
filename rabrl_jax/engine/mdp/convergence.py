"""Stopping rule shared by the soft value iteration solvers (§2, "Convergence"): the start, the
map-derived cap and the estimated remaining error (see :mod:`~rabrl_jax.engine.mdp.solver`)."""

from __future__ import annotations

import jax.numpy as jnp

from rabrl_jax.engine.mdp.spec import CAP_MARGIN, NEG, REACH, SolveSpec

ROUNDING_FLOOR = 8.0
"""Changes over two sweeps below this many ulps of the value are rounding, not progress."""


def cap(st: SolveSpec, d_max):
    """The iteration cap: ``cap_factor * d_max + CAP_MARGIN`` sweeps, or the fixed ``max_iters``."""
    if st.cap_factor > 0.0:
        return (st.cap_factor * d_max.astype(jnp.float32)).astype(jnp.int32) + CAP_MARGIN
    return jnp.array(st.max_iters, jnp.int32)


def estimate(delta, m_prev, rho_prev, block: int, values, cells, dtype, m_mid=None):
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


def start(init, reward, goal_mask, reach_all):
    """``(values, reached)`` at the start: ``NEG`` except the goal, or the warm start."""
    v0 = jnp.where(goal_mask, 0.0, NEG).astype(reward.dtype)
    if init is None:
        return v0, goal_mask
    warm = reach_all & (init > REACH) & ~goal_mask
    return jnp.where(warm, init.astype(reward.dtype), v0), warm | goal_mask
