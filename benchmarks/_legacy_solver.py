"""A copy of the engine's first soft value iteration, kept here (not in the library) so that
the benchmarks compare the library's solvers against it in one run.

It starts the deterministic undiscounted case from the max-plus fixed point, then runs linear
sweeps re-centred every :data:`LEGACY_BLOCK`; it stops when the per-sweep change is below ``tol``
(on long paths that is not the error, docs/method.md §2 "Convergence") and caps at the fixed
``10 (H + W) + 500`` sweeps. The batched posterior it ran under was one ``vmap`` over a chunk.
"""

from __future__ import annotations

import functools
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from rabrl_jax.engine import budget, exact
from rabrl_jax.engine.devices import batch_map, resolve_devices
from rabrl_jax.engine.mdp import (
    NEG,
    REACH,
    Dynamics,
    SolveSpec,
    demo_arrays,
    goal_masks,
    reward_map,
)
from rabrl_jax.engine.mdp.bellman import bellman, neighbours
from rabrl_jax.engine.mdp.likelihood import ll_from_values
from rabrl_jax.engine.posterior import Posterior
from rabrl_jax.engine.reward_space import default_step_cost


class LegacyResult(NamedTuple):
    values: jax.Array
    converged: jax.Array
    num_iters: jax.Array
    max_plus_iters: jax.Array
    error: jax.Array


def legacy_spec(mdp, max_iters: int | None = None) -> SolveSpec:
    """The spec the old solver ran with: tol 1e-6 (float32) / 1e-11 (float64), fixed cap."""
    H, W = mdp.shape
    tol = 1e-6 if mdp.dtype == jnp.float32 else 1e-11
    cap = max_iters or 10 * (H + W) + 500
    return SolveSpec(mdp.offsets, mdp.slip, 1.0, None, tol, int(cap), "legacy", 0.0)


HARD_BLOCK = 4
"""Max-plus sweeps between convergence checks of the legacy scaled solver's start."""

LEGACY_BLOCK = 16
"""Sweeps between re-centrings of the legacy scaled solver."""


def legacy_soft_vi(reward, goal_mask, dyn: Dynamics, st: SolveSpec) -> LegacyResult:
    """Log-space sweeps from ``V = NEG`` until ``max |V_new - V| / max(1, |V|) < tol``."""
    if st.slip == 0.0 and st.discount == 1.0:
        return legacy_soft_vi_scaled(reward, goal_mask, dyn, st)
    v0 = jnp.where(goal_mask, 0.0, NEG).astype(reward.dtype)

    def cond(carry):
        _, delta, it = carry
        return (delta >= st.tol) & (it < st.max_iters)

    def body(carry):
        v, _, it = carry
        new = bellman(v, reward, goal_mask, dyn, st)
        reach = new > REACH
        rel = jnp.abs(new - v) / jnp.maximum(1.0, jnp.abs(new))
        delta = jnp.max(jnp.where(reach, rel, 0.0))
        return new, delta, it + 1

    init = (v0, jnp.array(jnp.inf, reward.dtype), jnp.array(0, jnp.int32))
    v, delta, it = jax.lax.while_loop(cond, body, init)
    zero = jnp.array(0, jnp.int32)
    return LegacyResult(v, delta < st.tol, it, zero, delta)


def legacy_soft_vi_scaled(reward, goal_mask, dyn: Dynamics, st: SolveSpec) -> LegacyResult:
    r"""Soft value iteration for deterministic, undiscounted moves, in a re-centred exp domain.

    The same iterates as the log-domain sweep ``V <- r + logsumexp_a V(s + o_a)``, computed
    without an ``exp`` per cell and move. With ``Z = exp(V - L)`` for a reference ``L`` the
    sweep is linear (a Jacobi step of the soft Bellman system):

    .. math:: Z'(s) = \sum_a K_a(s) Z(s + o_a), \qquad K_a(s) = \exp(r(s) + L(s + o_a) - L(s)).

    1. ``L`` starts as the hard (max-plus) fixed point ``L(s) = r(s) + max_a L(s + o_a)``,
       found with max/add sweeps only (it also decides reachability).
    2. Blocks of :data:`LEGACY_BLOCK` linear sweeps follow; after each block ``L <- L + log Z``
       (re-centring) and ``K`` is recomputed: one ``exp`` per cell and move per block.

    Starting from the hard fixed point, the soft iterates increase monotonically and each sweep
    changes ``V`` by at most ``log A``, so ``K <= A`` and ``Z <= A^block``: nothing overflows
    whatever the reward scale (very negative ``K`` exponents only underflow, harmlessly).
    """
    offs = st.offsets
    dtype = reward.dtype
    free = dyn.passable & ~goal_mask
    fixed = jnp.where(goal_mask, 0.0, NEG).astype(dtype)

    def hard_cond(carry):
        _, changed, it = carry
        return changed & (it < st.max_iters)

    def hard_sweep(lv):
        nb = neighbours(lv, offs, NEG)
        m = nb[0]
        for x in nb[1:]:
            m = jnp.maximum(m, x)
        return jnp.where(free, jnp.maximum(reward + m, NEG), fixed)

    def hard_body(carry):  # HARD_BLOCK sweeps per convergence check
        lv, _, it = carry
        for _ in range(HARD_BLOCK - 1):
            lv = hard_sweep(lv)
        new = hard_sweep(lv)
        return new, jnp.any(new != lv), it + HARD_BLOCK

    lv, changed, it_hard = jax.lax.while_loop(
        hard_cond, hard_body, (fixed, jnp.array(True), jnp.array(0, jnp.int32))
    )
    reach = lv > REACH
    active = free & reach
    goal_z = goal_mask.astype(dtype)

    def sweep(z, k):
        nz = neighbours(z, offs, 0.0)
        s = k[0] * nz[0]
        for ka, za in zip(k[1:], nz[1:], strict=True):
            s = s + ka * za
        return jnp.where(active, s, goal_z)

    def cond(carry):
        _, delta, it = carry
        return (delta >= st.tol) & (it < st.max_iters)

    def body(carry):
        lc, _, it = carry
        k = [jnp.exp(jnp.clip(reward + n - lc, -85.0, 85.0)) for n in neighbours(lc, offs, 0.0)]
        z = jnp.where(reach, 1.0, 0.0).astype(dtype)
        z = jax.lax.fori_loop(0, LEGACY_BLOCK - 1, lambda _, z: sweep(z, k), z, unroll=5)
        z_last = sweep(z, k)
        safe = jnp.where(active, 1.0, 0.0)
        v_prev = jnp.log(jnp.where(active, z, 1.0))
        v_new = jnp.log(jnp.where(active, z_last, 1.0))
        new_lc = lc + v_new * safe
        rel = jnp.abs(v_new - v_prev) / jnp.maximum(1.0, jnp.abs(new_lc))
        delta = jnp.max(jnp.where(active, rel, 0.0))
        return new_lc, delta, it + LEGACY_BLOCK

    lc0 = jnp.where(reach, lv, 0.0)
    init = (lc0, jnp.array(jnp.inf, dtype), it_hard)
    lc, delta, it = jax.lax.while_loop(cond, body, init)
    v = jnp.where(reach, lc, NEG)
    return LegacyResult(v, (delta < st.tol) & ~changed, it - it_hard, it_hard, delta)


@functools.lru_cache(maxsize=16)
def _chunk_fn(st: SolveSpec, sub: int):
    def fn(thetas, c, arrays, dyn: Dynamics):
        def one(theta):
            r = reward_map(dyn.features, theta, c)
            masks = goal_masks(arrays.goals, r.shape)
            vals = jax.vmap(lambda m: legacy_soft_vi(r, m, dyn, st))(masks)
            res = ll_from_values(vals, r, arrays, dyn, st)
            return res.log_likelihood, res.converged, res.num_iters, vals.max_plus_iters

        if sub and sub < thetas.shape[0]:
            return jax.lax.map(one, thetas, batch_size=sub)
        return jax.vmap(one)(thetas)

    return fn


def solve_batch(mdp, arrays, thetas, c, st, *, chunk, devices, sub_batch=0):
    """``(ll [n, M], converged [n, G], soft sweeps [n, G], max-plus sweeps [n, G])``."""
    n = thetas.shape[0]
    chunk = min(chunk, -(-n // len(devices)) * len(devices))
    run = batch_map(_chunk_fn(st, int(sub_batch)), devices)
    outs = []
    for start in range(0, n, chunk):
        stop = min(start + chunk, n)
        block = np.zeros((chunk, thetas.shape[1]), np.float64)
        block[: stop - start] = thetas[start:stop]
        out = jax.device_get(
            run(jnp.asarray(block, mdp.dtype), jnp.asarray(c, mdp.dtype), arrays, mdp.dynamics)
        )
        outs.append([np.asarray(x)[: stop - start] for x in out])
    return tuple(np.concatenate([o[i] for o in outs]) for i in range(4))


def legacy_posterior(mdp, demos, space, *, beta, prior, step_cost=None, max_iters=None):
    """The exact posterior with the old solver and its batching (one ``vmap`` per chunk)."""
    arrays = demo_arrays(mdp, demos)
    betas = np.atleast_1d(np.asarray(beta, np.float64))
    c = default_step_cost(mdp, space, betas) if step_cost is None else step_cost
    st = legacy_spec(mdp, max_iters)
    devs = resolve_devices(None)
    G = int(arrays.goals.shape[0])
    chunk = budget.chunk_size_for(mdp, G, budget.DEFAULT_MEMORY_BUDGET, len(devs))
    thetas = (betas[:, None, None] * space.weights[None]).reshape(-1, space.num_features)
    t0 = time.perf_counter()
    ll, conv, iters, _ = solve_batch(mdp, arrays, thetas, c, st, chunk=chunk, devices=devs)
    seconds = time.perf_counter() - t0
    settings = budget.ExecutionSettings(max_seconds=None)
    p = exact.prepare(
        mdp,
        demos,
        space,
        beta=beta,
        prior=prior,
        step_cost=c,
        options=None,
        settings=settings,
        what="reward space",
    )  # fmt: skip: the checks, the prior and the assembly of the library, all rows solved
    return Posterior.from_assembled(p, exact.assemble(p, ll, conv, iters, seconds))
