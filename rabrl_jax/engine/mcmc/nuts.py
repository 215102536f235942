"""NUTS with Stan-style window adaptation (``blackjax.nuts``, ``blackjax.window_adaptation``).

One chain; :mod:`rabrl_jax.engine.mcmc.chains` vmaps over chains. Warm-up tunes the step size
and a diagonal inverse mass matrix (target acceptance :data:`TARGET_ACCEPT`).
"""

from __future__ import annotations

import blackjax
import jax.numpy as jnp

__all__ = ["TARGET_ACCEPT", "step", "warmup"]

TARGET_ACCEPT = 0.8
"""Target mean acceptance probability of the step-size adaptation."""


def warmup(logdensity, key, z0, num_warmup: int):
    """Adapt one chain from ``z0 [D]``; returns ``(state, params)`` with ``params`` the
    ``step_size`` and ``inverse_mass_matrix [D]``. ``num_warmup == 0``: step 0.1, unit mass."""
    if num_warmup == 0:
        state = blackjax.nuts.init(z0, logdensity)
        params = {"step_size": jnp.asarray(0.1, z0.dtype), "inverse_mass_matrix": jnp.ones_like(z0)}
        return state, params
    adapt = blackjax.window_adaptation(
        blackjax.nuts,
        logdensity,
        initial_step_size=jnp.asarray(1.0, z0.dtype),
        initial_inverse_mass_matrix=jnp.ones_like(z0),
        target_acceptance_rate=TARGET_ACCEPT,
        adaptation_info_fn=blackjax.adaptation.base.get_filter_adapt_info_fn(),
    )
    (state, params), _ = adapt.run(key, z0, num_steps=num_warmup)
    params = {
        "step_size": jnp.asarray(params["step_size"], z0.dtype),
        "inverse_mass_matrix": jnp.asarray(params["inverse_mass_matrix"], z0.dtype),
    }
    return state, params


def step(logdensity, key, state, params):
    """One NUTS transition: ``(state, position [D], (acceptance, divergent, leapfrog steps))``."""
    state, info = blackjax.nuts(logdensity, **params).step(key, state)
    return (
        state,
        state.position,
        (info.acceptance_rate, info.is_divergent, info.num_integration_steps),
    )
