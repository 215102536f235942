"""Running several chains of one sampler in a ``vmap``: compilation and the sampling loop.

:func:`compiled` builds, once per (density, sampler, warm-up length), the jitted chain-vmapped
log-density, warm-up, start of sampling and sampling chunk; :func:`run_chains` warms up and
samples ``C`` chains, in 10 chunks when a progress bar is shown.

Warm starts (§11.4, ``density.warm_start``): MALA and RWM sample with the kernels of
:data:`WARM_KERNELS`, whose states carry the soft values of each chain's position; the
proposal's solves start from them and return the proposal's values, which become the chain's
when it is accepted (one solve per proposal, as cold). NUTS keeps blackjax's kernel and
:func:`_warm_chunk`: every solve of a transition starts from the values of its start, at the
cost of one extra solve per transition. Warm-up always runs cold.
"""

from __future__ import annotations

import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from rabrl_jax.engine.mcmc import mala, nuts, rwm

__all__ = ["KERNELS", "SAMPLERS", "WARM_KERNELS", "chain_dtype", "compiled", "run_chains"]

KERNELS = {
    "nuts": (nuts.warmup, nuts.step),
    "mala": (mala.warmup, mala.step),
    "rwm": (rwm.warmup, rwm.step),
}
"""``sampler name -> (warmup(logdensity, key, z0, num_warmup), step(logdensity, key, state,
params))``, both for one chain."""

WARM_KERNELS = {
    "mala": (mala.warm_init, mala.warm_step),
    "rwm": (rwm.warm_init, rwm.warm_step),
}
"""``sampler name -> (init(state, values), step(evaluate, key, state, params))``: the sampling
kernels that carry the soft values (``evaluate(z, values) -> (log-density, values)``)."""

SAMPLERS = tuple(KERNELS)
"""Sampler names accepted by :func:`rabrl_jax.mcmc_posterior`."""


def chain_dtype():
    """Dtype of the chains' state: float64 when ``jax_enable_x64`` is on (blackjax's adaptation
    mixes in float64 constants then), else float32. The log-density itself runs in the map's
    (or the given) dtype."""
    return jnp.float64 if jax.config.jax_enable_x64 else jnp.float32


@functools.lru_cache(maxsize=64)
def compiled(density, sampler: str, num_warmup: int):
    """jitted, chain-vmapped ``(logdensity, warmup, start, sample_chunk)`` for a hashable
    density ``density(data, z)`` with a method ``density.output(data, z)`` giving what is
    recorded per sample. ``logdensity(z [C, D], data)`` returns ``(log-density [C],
    diagnostics)``: those of ``density.checked(data, z)`` where the density has that method
    (one program checks the chains' start and end), else ``None``. The jit cache is shared by
    calls with equal densities (bound methods compare their ``self`` by identity, so the
    density object itself is the key). ``start`` turns the warm-up's states into the sampling
    states (adds the values for warm starts)."""
    warm, step = KERNELS[sampler]
    carried = getattr(density, "warm_start", False) and sampler in WARM_KERNELS

    def logdensity_many(z, data):
        if hasattr(density, "checked"):  # with the solves' diagnostics
            return jax.vmap(lambda zz: density.checked(data, zz))(z)
        return jax.vmap(lambda zz: density(data, zz))(z), None

    def warmup_one(key, z0, data):
        return warm(functools.partial(density, data), key, z0, num_warmup)

    def start_one(state, data):
        if not carried:
            return state
        init, _ = WARM_KERNELS[sampler]
        return init(state, density.evaluate(data, state.position, None)[1])

    def chunk_one(keys, state, params, data):
        if carried:
            step_warm = WARM_KERNELS[sampler][1]
            ev = functools.partial(density.evaluate, data)

            def body_warm(st, k):
                st, z, (acc, div, nsteps) = step_warm(ev, k, st, params)
                return st, (density.output(data, z), st.logdensity, acc, div, nsteps)

            return jax.lax.scan(body_warm, state, keys)
        if getattr(density, "warm_start", False):
            return _warm_chunk(density, step, keys, state, params, data)
        ld = functools.partial(density, data)

        def body(st, k):
            st, z, (acc, div, nsteps) = step(ld, k, st, params)
            return st, (density.output(data, z), st.logdensity, acc, div, nsteps)

        return jax.lax.scan(body, state, keys)

    return (
        jax.jit(logdensity_many),
        jax.jit(jax.vmap(warmup_one, in_axes=(0, 0, None))),
        jax.jit(jax.vmap(start_one, in_axes=(0, None))),
        jax.jit(jax.vmap(chunk_one, in_axes=(0, 0, 0, None))),
    )


def _warm_chunk(density, step, keys, state, params, data):
    """Sampling steps of a blackjax kernel (NUTS) that carry the soft values of the chain's
    last position and start every solve of the next step from them (§11.4): one extra warm
    solve per step, since blackjax's kernels do not return the values they solved."""
    warm0 = density.values(data, state.position)

    def body(carry, k):
        st, warm = carry
        dw = data._replace(warm=warm)
        st, z, (acc, div, nsteps) = step(functools.partial(density, dw), k, st, params)
        warm = density.values(dw, st.position)
        return (st, warm), (density.output(data, z), st.logdensity, acc, div, nsteps)

    (state, _), out = jax.lax.scan(body, (state, warm0), keys)
    return state, out


_AOT_CACHE: dict = {}


def _aot(fn, *args):
    """Ahead-of-time compiled ``fn`` for the shapes of ``args`` (cached), so that sampling is
    timed without compilation."""
    leaves, tree = jax.tree_util.tree_flatten(args)
    sig = (fn, tree, tuple((jnp.shape(x), jnp.result_type(x)) for x in leaves))
    if sig not in _AOT_CACHE:
        if len(_AOT_CACHE) > 64:
            _AOT_CACHE.clear()
        _AOT_CACHE[sig] = fn.lower(*args).compile()
    return _AOT_CACHE[sig]


def run_chains(
    density,
    data,
    z0: np.ndarray,
    key,
    *,
    sampler: str,
    num_samples: int,
    num_warmup: int,
    dtype,
    progress: bool,
):
    """Warm up and sample ``C`` chains from ``z0 [C, D]``.

    Returns:
      ``(outputs [C, S, D] float64, logdensity [C, S] float64, info)`` with ``info`` a dict of
      ``acceptance_rate [C]``, ``divergences [C]``, ``grad_evals [C]``, ``step_size``, the
      warm-up, compile and sampling seconds, and ``last_position [C, D]`` (each chain's last
      position, in the sampler's space).
    """
    C = z0.shape[0]
    _, warm, start, chunk = compiled(density, sampler, num_warmup)
    k_warm, k_sample = jax.random.split(key)
    z0j = jnp.asarray(z0, dtype)
    t0 = time.perf_counter()
    states, params = warm(jax.random.split(k_warm, C), z0j, data)
    states = start(states, data)
    jax.block_until_ready(states)
    warmup_seconds = time.perf_counter() - t0
    keys = jax.vmap(lambda k: jax.random.split(k, num_samples))(jax.random.split(k_sample, C))
    n_chunks = 10 if (progress and num_samples >= 10) else 1
    size = -(-num_samples // n_chunks)
    bounds = [(s, min(s + size, num_samples)) for s in range(0, num_samples, size)]
    t0 = time.perf_counter()
    programs = {}
    for a, b in bounds:
        if b - a not in programs:
            programs[b - a] = _aot(chunk, keys[:, a:b], states, params, data)
    compile_seconds = time.perf_counter() - t0
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=num_samples, unit="sample", desc=f"mcmc ({sampler}, {C} chains)")
    outs = []
    t0 = time.perf_counter()
    try:
        for a, b in bounds:
            states, out = programs[b - a](keys[:, a:b], states, params, data)
            jax.block_until_ready(out)
            outs.append(jax.device_get(out))
            if bar is not None:
                bar.update(b - a)
    finally:
        if bar is not None:
            bar.close()
    sampling_seconds = time.perf_counter() - t0
    w, ld, acc, div, nsteps = (np.concatenate([o[j] for o in outs], axis=1) for j in range(5))
    info = dict(
        acceptance_rate=acc.mean(1),
        divergences=div.sum(1).astype(int),
        grad_evals=nsteps.sum(1).astype(int),
        step_size=np.asarray(params["step_size"], np.float64),
        warmup_seconds=warmup_seconds,
        compile_seconds=compile_seconds,
        sampling_seconds=sampling_seconds,
        last_position=np.asarray(states.position),
    )
    return np.asarray(w, np.float64), np.asarray(ld, np.float64), info
