"""Random-walk Metropolis, one coordinate at a time (the PolicyWalk proposal).

Built on ``blackjax.additive_step_random_walk``; one sample is a systematic sweep over the
``D`` coordinates, each with its own Gaussian scale tuned by dual averaging (target
:data:`TARGET_ACCEPT`). One chain; :mod:`rabrl_jax.engine.mcmc.chains` vmaps over chains.
"""

from __future__ import annotations

import blackjax
import jax
import jax.numpy as jnp

__all__ = ["TARGET_ACCEPT", "coordinate_step", "step", "sweep", "warmup"]

TARGET_ACCEPT = 0.44
"""Target acceptance probability of each coordinate's scale adaptation."""


def coordinate_step(scale, i):
    """Symmetric proposal moving coordinate ``i`` only: ``z_i + scale_i * N(0, 1)``."""

    def random_step(key, position):
        eps = jax.random.normal(key, (), position.dtype) * scale[i]
        return jnp.zeros_like(position).at[i].set(eps)

    return random_step


def sweep(logdensity, key, state, scale):
    """One systematic sweep over the coordinates; returns ``(state, acceptance [D])``."""
    kernel = blackjax.additive_step_random_walk.build_kernel()
    D = state.position.shape[-1]

    def body(st, xs):
        i, k = xs
        st, info = kernel(k, st, logdensity, coordinate_step(scale, i))
        return st, info.acceptance_rate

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
