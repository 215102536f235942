"""Random-walk Metropolis, one coordinate at a time (the PolicyWalk proposal).

Built on ``blackjax.additive_step_random_walk``; one sample is a systematic sweep over the
``D`` coordinates, each with its own Gaussian scale tuned by dual averaging (target
:data:`TARGET_ACCEPT`). One chain; :mod:`rabrl_jax.engine.mcmc.chains` vmaps over chains.

With warm starts (§11.4) sampling uses :func:`warm_step`: blackjax's random-walk transition
(same keys, same arithmetic) on a :class:`WarmState` that carries the soft values of the
chain's position; each proposal is solved from them and its values are kept when accepted.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import blackjax
import jax
import jax.numpy as jnp
from blackjax.mcmc.proposal import safe_energy_diff, static_binomial_sampling

__all__ = [
    "TARGET_ACCEPT",
    "WarmState",
    "coordinate_step",
    "step",
    "sweep",
    "warm_init",
    "warm_kernel",
    "warm_step",
    "warmup",
]

TARGET_ACCEPT = 0.44
"""Target acceptance probability of each coordinate's scale adaptation."""


def coordinate_step(scale, i):
    """Symmetric proposal moving coordinate ``i`` only: ``z_i + scale_i * N(0, 1)``."""

    def random_step(key, position):
        eps = jax.random.normal(key, (), position.dtype) * scale[i]
        return jnp.zeros_like(position).at[i].set(eps)

    return random_step


class WarmState(NamedTuple):
    """A random-walk chain's state with the soft values of its position.

    Attributes:
      position: ``[D]``.
      logdensity: scalar.
      values: ``[G, H, W]`` soft values at ``position`` (any pytree).
    """

    position: jax.Array
    logdensity: jax.Array
    values: Any


def warm_init(state, values) -> WarmState:
    """A :class:`WarmState` from blackjax's ``RWState`` and the values at its position."""
    return WarmState(state.position, state.logdensity, values)


def warm_kernel(key, state: WarmState, evaluate, random_step):
    """blackjax's additive-step random-walk transition on a :class:`WarmState`, for
    ``evaluate(position, values) -> (log-density, values)``: the proposal is solved from
    ``state.values`` and keeps its values when accepted (same keys and arithmetic as
    ``blackjax.additive_step_random_walk.build_kernel()``).

    Returns:
      ``(state, acceptance probability)``.
    """
    key_proposal, key_accept = jax.random.split(key, 2)
    position = state.position + random_step(key_proposal, state.position)
    ld, values = evaluate(position, state.values)
    new = WarmState(position, ld, values)
    log_p_accept = safe_energy_diff(-state.logdensity, -new.logdensity)
    accepted, (_, p_accept, _) = static_binomial_sampling(key_accept, log_p_accept, state, new)
    return accepted, p_accept


def sweep(logdensity, key, state, scale, kernel=None):
    """One systematic sweep over the coordinates; returns ``(state, acceptance [D])``.
    ``kernel``: blackjax's additive-step kernel (default), or :func:`warm_kernel` for a
    :class:`WarmState` and ``logdensity(z, values)``."""
    if kernel is None:
        base = blackjax.additive_step_random_walk.build_kernel()

        def kernel(k, st, ld, random_step):
            st, info = base(k, st, ld, random_step)
            return st, info.acceptance_rate

    D = state.position.shape[-1]

    def body(st, xs):
        i, k = xs
        return kernel(k, st, logdensity, coordinate_step(scale, i))

    return jax.lax.scan(body, state, (jnp.arange(D), jax.random.split(key, D)))


def warmup(logdensity, key, z0, num_warmup: int):
    """Tune the ``[D]`` proposal scales by dual averaging; returns ``(state, params)`` with
    ``params = {"step_size": [D]}`` (0.5 each when ``num_warmup == 0``)."""
    da_init, da_update, da_final = blackjax.adaptation.step_size.dual_averaging_adaptation(
        TARGET_ACCEPT
    )
    D = z0.shape[-1]
    state = blackjax.additive_step_random_walk.init(z0, logdensity)
    init_scale = jnp.full((D,), 0.5, z0.dtype)
    if num_warmup == 0:
        return state, {"step_size": init_scale}
    da0 = jax.vmap(da_init)(init_scale)

    def body(carry, k):
        st, da = carry
        st, acc = sweep(logdensity, k, st, jnp.exp(da.log_step_size).astype(z0.dtype))
        return (st, jax.vmap(da_update)(da, acc)), None

    (state, da), _ = jax.lax.scan(body, (state, da0), jax.random.split(key, num_warmup))
    return state, {"step_size": jax.vmap(da_final)(da).astype(z0.dtype)}


def step(logdensity, key, state, params):
    """One sweep: ``(state, position [D], (mean acceptance, False, D))``."""
    state, acc = sweep(logdensity, key, state, params["step_size"])
    D = state.position.shape[-1]
    return state, state.position, (jnp.mean(acc), jnp.zeros((), bool), jnp.asarray(D, jnp.int32))


def warm_step(evaluate, key, state: WarmState, params):
    """One sweep carrying the values (:func:`warm_kernel`), for ``evaluate(z, values) ->
    (log-density, values)``: as :func:`step`."""
    state, acc = sweep(evaluate, key, state, params["step_size"], warm_kernel)
    D = state.position.shape[-1]
    return state, state.position, (jnp.mean(acc), jnp.zeros((), bool), jnp.asarray(D, jnp.int32))
