"""MALA with a diagonal preconditioner (``blackjax.mala``).

Warm-up tunes the step size with blackjax's dual averaging
(``blackjax.adaptation.step_size.dual_averaging_adaptation``, target :data:`TARGET_ACCEPT`) and
per-coordinate scales with blackjax's Welford estimator over Stan-like doubling windows
(:func:`metric_schedule`); MALA then runs in the rescaled coordinates ``u = z / scale``.
One chain; :mod:`rabrl_jax.engine.mcmc.chains` vmaps over chains.

With warm starts (§11.4) sampling uses :func:`warm_step`, blackjax's MALA transition (same
keys, same arithmetic) on a :class:`WarmState` that also carries the soft values of the
chain's position: the proposal's solves start from them, the proposal's own values come back
from the same evaluation (no extra solve), and they become the chain's when it is accepted.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import blackjax
import jax
import jax.numpy as jnp
import numpy as np
from blackjax.mcmc.proposal import safe_energy_diff, static_binomial_sampling
from blackjax.util import generate_gaussian_noise

__all__ = [
    "TARGET_ACCEPT",
    "WarmState",
    "metric_schedule",
    "scaled_step",
    "step",
    "warm_init",
    "warm_kernel",
    "warm_step",
    "warmup",
]

TARGET_ACCEPT = 0.574
"""Target mean acceptance probability of the step-size adaptation."""


def metric_schedule(num_warmup: int) -> tuple[np.ndarray, np.ndarray]:
    """Stan-like warm-up schedule: ``(collect [N], window_end [N])`` bool. A 15% initial buffer
    (step size only), then doubling windows (1:2:4:8) over the next 75% that estimate the
    metric, then a 10% final buffer (step size only). Fewer than 20 steps: step size only."""
    collect = np.zeros(num_warmup, bool)
    end = np.zeros(num_warmup, bool)
    if num_warmup < 20:
        return collect, end
    start = int(0.15 * num_warmup)
    stop = num_warmup - int(0.1 * num_warmup)
    sizes = np.array([1, 2, 4, 8]) * (stop - start) // 15
    sizes[-1] = stop - start - sizes[:-1].sum()
    pos = start
    for n in sizes:
        collect[pos : pos + n] = True
        end[pos + n - 1] = True
        pos += n
    return collect, end


class WarmState(NamedTuple):
    """A MALA chain's state with the soft values of its position (the warm start).

    Attributes:
      position: ``[D]``.
      logdensity: scalar.
      logdensity_grad: ``[D]``.
      values: ``[G, H, W]`` soft values at ``position`` (any pytree: carried, never mixed).
    """

    position: jax.Array
    logdensity: jax.Array
    logdensity_grad: jax.Array
    values: Any


def warm_init(state, values) -> WarmState:
    """A :class:`WarmState` from blackjax's ``MALAState`` and the values at its position."""
    return WarmState(state.position, state.logdensity, state.logdensity_grad, values)


def _transition_energy(state, new_state, step_size):
    """blackjax.mala's energy of the move ``state -> new_state`` (same arithmetic)."""
    theta = state.position - new_state.position - step_size * new_state.logdensity_grad
    return -new_state.logdensity + 0.25 * (1.0 / step_size) * jnp.sum(theta * theta)


def warm_kernel(key, state: WarmState, evaluate, step_size):
    """blackjax.mala's transition on a :class:`WarmState`, for ``evaluate(position, values)
    -> (log-density, values)`` (differentiable in ``position``): the proposal is evaluated
    warm-started from ``state.values`` and carries its own values; same keys and arithmetic
    as ``blackjax.mala.build_kernel()``, so with the same log-density the same transition.

    Returns:
      ``(state, blackjax MALAInfo)``.
    """
    key_integrator, key_rmh = jax.random.split(key)
    noise = generate_gaussian_noise(key_integrator, state.position)
    position = state.position + step_size * state.logdensity_grad + jnp.sqrt(2 * step_size) * noise
    (ld, values), grad = jax.value_and_grad(evaluate, has_aux=True)(position, state.values)
    new = WarmState(position, ld, grad, values)
    log_p_accept = safe_energy_diff(
        _transition_energy(new, state, step_size), _transition_energy(state, new, step_size)
    )
    accepted, (do_accept, p_accept, _) = static_binomial_sampling(key_rmh, log_p_accept, state, new)
    return accepted, blackjax.mcmc.mala.MALAInfo(p_accept, do_accept)


def scaled_step(kernel, logdensity, key, state, scale, step_size):
    """One MALA step in the rescaled coordinates ``u = z / scale``; ``state`` is in ``z``
    (blackjax's ``MALAState``, or a :class:`WarmState` with :func:`warm_kernel` and
    ``logdensity(z, values)``)."""

    def ld_u(u, *aux):
        return logdensity(u * scale, *aux)

    u_state = state._replace(
        position=state.position / scale, logdensity_grad=state.logdensity_grad * scale
    )
    u_state, info = kernel(key, u_state, ld_u, step_size)
    new = u_state._replace(
        position=u_state.position * scale, logdensity_grad=u_state.logdensity_grad / scale
    )
    return new, info


def warmup(logdensity, key, z0, num_warmup: int):
    """MALA warm-up: the step size by blackjax's dual averaging throughout, and a diagonal
    preconditioner (per-coordinate scales) from blackjax's Welford estimator over doubling
    windows (:func:`metric_schedule`); both restart after each window.

    Returns:
      ``(state, params)`` with ``params = {"step_size": scalar, "scale": [D]}``.
    """
    D = z0.shape[-1]
    da_init, da_update, da_final = blackjax.adaptation.step_size.dual_averaging_adaptation(
        TARGET_ACCEPT
    )
    w_init, w_update, w_final = blackjax.adaptation.mass_matrix.welford_algorithm(True)
    kernel = blackjax.mala.build_kernel()
    ones = jnp.ones_like(z0)
    init_step = jnp.asarray(0.1, z0.dtype)
    state = blackjax.mala.init(z0, logdensity)
    if num_warmup == 0:
        return state, {"step_size": init_step, "scale": ones}
    collect, end = metric_schedule(num_warmup)

    def wf_zero():
        wf = w_init(D)
        return type(wf)(wf.mean.astype(z0.dtype), wf.m2.astype(z0.dtype), jnp.asarray(0))

    def body(carry, xs):
        st, da, wf, scale = carry
        k, col, fin = xs
        step_size = jnp.exp(da.log_step_size).astype(z0.dtype)
        st, info = scaled_step(kernel, logdensity, k, st, scale, step_size)
        da = da_update(da, info.acceptance_rate)
        wf = jax.lax.cond(col, lambda: w_update(wf, st.position), lambda: wf)

        def new_window():
            var, n, _ = w_final(wf)
            # shrink towards a small multiple of the identity, as Stan does for its metric
            var = (n / (n + 5.0)) * var + 1e-3 * (5.0 / (n + 5.0))
            # a window of one sample (short warm-ups) has no variance: keep the scale
            new_scale = jnp.where(n > 1, jnp.sqrt(var).astype(z0.dtype), scale)
            return da_init(jnp.asarray(1.0, z0.dtype)), wf_zero(), new_scale

        da, wf, scale = jax.lax.cond(fin, new_window, lambda: (da, wf, scale))
        return (st, da, wf, scale), None

    (state, da, _, scale), _ = jax.lax.scan(
        body,
        (state, da_init(init_step), wf_zero(), ones),
        (jax.random.split(key, num_warmup), jnp.asarray(collect), jnp.asarray(end)),
    )
    return state, {"step_size": jnp.asarray(da_final(da), z0.dtype), "scale": scale}


def step(logdensity, key, state, params):
    """One preconditioned MALA transition: ``(state, position [D], (acceptance, False, 1))``."""
    kernel = blackjax.mala.build_kernel()
    state, info = scaled_step(kernel, logdensity, key, state, params["scale"], params["step_size"])
    one = jnp.ones((), jnp.int32)
    return state, state.position, (info.acceptance_rate, jnp.zeros((), bool), one)


def warm_step(evaluate, key, state: WarmState, params):
    """One preconditioned MALA transition carrying the values (:func:`warm_kernel`), for
    ``evaluate(z, values) -> (log-density, values)``: ``(state, position [D], (acceptance,
    False, 1))``, the same transition as :func:`step` for the same log-density."""
    state, info = scaled_step(
        warm_kernel, evaluate, key, state, params["scale"], params["step_size"]
    )
    one = jnp.ones((), jnp.int32)
    return state, state.position, (info.acceptance_rate, jnp.zeros((), bool), one)
