"""Continuous posteriors over reward weights by MCMC (SPEC 4-5).

The discrete posterior (:func:`rabrl_jax.discrete_posterior`) grows as ``|W|^D``. For more
features or finer values this module samples the continuous posterior over ``w in R^D``

.. math:: \\log p(w | D) = \\sum_i \\log P(\\xi_i | w) + \\log p(w) + \\text{const}

(SPEC 2 likelihood, SPEC 4 continuous priors) with `blackjax <https://blackjax-devs.github.io>`_
samplers, several chains in one ``vmap``, and selects risk-averse weights from histograms of
the samples on user bins (SPEC 5)::

    res = rabrl_jax.mcmc_posterior(mdp, demos, beta=1.0, prior=GaussianPrior(0.0, 1.0),
                                   step_cost=5.0, key=jax.random.key(0))
    print(res.summary())
    w = res.risk_averse_weights(0.1)

Samplers (``sampler=``):

- ``"nuts"`` (default): ``blackjax.nuts`` with ``blackjax.window_adaptation`` (step size and
  diagonal mass matrix, target acceptance 0.8), one adaptation per chain.
- ``"mala"``: ``blackjax.mala`` with a diagonal preconditioner: warm-up tunes the step size with
  blackjax's dual averaging (``blackjax.adaptation.step_size.dual_averaging_adaptation``,
  target 0.574) and per-coordinate scales with blackjax's Welford estimator over Stan-like
  doubling windows; MALA then runs in the rescaled coordinates ``u = z / scale``.
- ``"rwm"``: random-walk Metropolis moving one coordinate at a time (the PolicyWalk proposal),
  built on ``blackjax.additive_step_random_walk``; one sample is a systematic sweep over the
  ``D`` coordinates, each with its own Gaussian scale tuned by dual averaging (target 0.44).

Support and priors. Priors with bounded support (:class:`BoxPrior`) are sampled in an
unconstrained space (a logistic transform with its log-Jacobian); samples are reported in weight
space. With the undiscounted model the soft values only converge when every step has negative
soft value (SPEC 2). The sampler's support is therefore restricted to the weight vectors with
``beta * max_s w . phi(s) + log|A| <= c - margin`` (``margin`` = :data:`BOUND_MARGIN`); outside
it the log-density is ``-inf`` and the solver never runs there. Choose ``step_cost`` so that
this region holds the posterior mass you care about (``step_cost=None`` uses
:func:`rabrl_jax.default_step_cost` for the bin values, which allows ``w_i`` up to about
``max(W) + 0.45 / beta`` for one-hot features).

Gradients (SPEC 2, issue 5). The log-likelihood gradient is feature matching. Two ways to get it
were compared with ``python benchmarks/bench_mcmc.py --grad-only`` (one ``value_and_grad`` of the
log-likelihood after compilation, median of 5; D=3 one-hot terrain, 4 demonstrations, 2 goals,
float32; CPU: 2 cores shared with other jobs, load average about 7, so the times are noisy). The
"unrolled" variant is ``jax.grad`` through a fixed ``K``-sweep ``fori_loop``
(``SolverOptions(horizon=K)``, ``K`` = the sweeps the converged solve needs, rounded up to 10);
"temp" is XLA's temporary buffer size of the compiled gradient:

=======  ===  ==============  ===============  ===========  =============  ===============
map      K    adjoint (ms)    unrolled (ms)    adjoint      unrolled       max |grad diff|
                                               temp (MiB)   temp (MiB)
=======  ===  ==============  ===============  ===========  =============  ===============
64x64    150  23              276              2.5          113            3.6e-4
128x128  290  654             2301             9.6          872            2.4e-3
=======  ===  ==============  ===============  ===========  =============  ===============

The ``custom_vjp`` (the engine's default, ``rabrl_jax.engine.mdp.demo_log_likelihood``,
whose backward pass is one forward visitation per goal) is kept: it was 3.5-12x faster and
used 45-90x less memory (it stores only the converged values, not all ``K`` sweeps), and it
needs no choice of ``K``. :data:`GRADIENT_FIGURES` holds the same numbers.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
import warnings
from typing import Any, NamedTuple

import blackjax
import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import gammaln

from rabrl_jax.engine import selection
from rabrl_jax.engine.mdp import (
    DemoArrays,
    Dynamics,
    GridMDP,
    SolverOptions,
    SolveSpec,
    demo_arrays,
    demo_log_likelihood,
    reward_map,
)

__all__ = [
    "BOUND_MARGIN",
    "DEFAULT_BIN_VALUES",
    "GRADIENT_FIGURES",
    "SAMPLERS",
    "BoxPrior",
    "DirichletSoftmaxPrior",
    "GaussianPrior",
    "MCMCDiagnostics",
    "MCMCResult",
    "default_prior",
    "mcmc_posterior",
    "sample_log_density",
]

SAMPLERS = ("nuts", "mala", "rwm")
"""Sampler names accepted by :func:`mcmc_posterior`."""

DEFAULT_BIN_VALUES = (-2.0, -1.0, 0.0, 1.0)
"""Default bin centres: the source's value set ``W`` (SPEC 3)."""

BOUND_MARGIN = 0.05
"""Margin below the step-cost convergence bound that limits the sampler's support (SPEC 2)."""

GRADIENT_FIGURES: dict[str, Any] = {
    "command": "python benchmarks/bench_mcmc.py --grad-only",
    "machine": "CPU, 2 cores shared (load average ~7), jax 0.10.2, float32, D=3",
    "64x64": dict(
        K=150,
        adjoint_ms=23.4,
        unrolled_ms=275.5,
        adjoint_temp_mib=2.47,
        unrolled_temp_mib=113.0,
        max_grad_diff=3.6e-4,
    ),
    "128x128": dict(
        K=290,
        adjoint_ms=653.6,
        unrolled_ms=2300.7,
        adjoint_temp_mib=9.63,
        unrolled_temp_mib=872.1,
        max_grad_diff=2.4e-3,
    ),
    "kept": "custom_vjp (adjoint)",
}
"""Gradient comparison (module docstring): adjoint ``custom_vjp`` vs ``jax.grad`` unrolled."""

_TARGET_ACCEPT = {"nuts": 0.8, "mala": 0.574, "rwm": 0.44}


# ----------------------------------------------------------------------------------------------
# priors


def _as_vector(x, name: str) -> tuple[float, ...]:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim > 1:
        raise ValueError(f"{name} must be a scalar or a 1-D sequence, got shape {a.shape}")
    if a.size == 0:
        raise ValueError(f"{name} is empty")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {np.atleast_1d(a).tolist()}")
    return tuple(float(v) for v in np.atleast_1d(a))


def _broadcast(v: tuple[float, ...], D: int, name: str) -> np.ndarray:
    if len(v) not in (1, D):
        raise ValueError(f"{name} has {len(v)} entries but the map has D = {D} features")
    return np.broadcast_to(np.asarray(v, np.float64), (D,)).copy()


class _ContinuousPrior:
    """Base of the continuous priors: a kind, two ``[D]`` parameter vectors, and the maps
    between weight space and the sampler's unconstrained space."""

    kind = "prior"

    def params(self, D: int) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - interface
        raise NotImplementedError

    def log_prob(self, w) -> jax.Array:
        """Log-density at ``w [..., D]`` (``-inf`` outside the support). jit-able."""
        w = jnp.asarray(w)
        a, b = (jnp.asarray(p, w.dtype) for p in self.params(w.shape[-1]))
        return _prior_log_prob(self.kind, a, b, w)

    def in_support(self, w) -> np.ndarray:
        """``[...]`` bool: ``w [..., D]`` lies in the (open) support."""
        w = np.asarray(w, np.float64)
        a, b = self.params(w.shape[-1])
        if self.kind == "box":
            return np.all((w > a) & (w < b), axis=-1)
        return np.all(np.isfinite(w), axis=-1)

    def default_position(self, D: int) -> np.ndarray:
        """``[D]`` a central point of the support (the chains start near it)."""
        a, b = self.params(D)
        if self.kind == "gaussian":
            return a
        if self.kind == "box":
            return 0.5 * (a + b)
        return np.zeros(D)


@dataclasses.dataclass(frozen=True)
class GaussianPrior(_ContinuousPrior):
    """Independent Gaussian prior ``w_i ~ N(mean_i, scale_i^2)`` (SPEC 4).

    Attributes:
      mean: scalar or ``[D]``.
      scale: scalar or ``[D]`` standard deviations, ``> 0``.
    """

    mean: Any = 0.0
    scale: Any = 1.0
    kind = "gaussian"

    def __post_init__(self):
        object.__setattr__(self, "mean", _as_vector(self.mean, "GaussianPrior mean"))
        s = _as_vector(self.scale, "GaussianPrior scale")
        if min(s) <= 0:
            raise ValueError(f"GaussianPrior scale must be > 0, got {list(s)}")
        object.__setattr__(self, "scale", s)

    def params(self, D: int):
        return _broadcast(self.mean, D, "GaussianPrior mean"), _broadcast(
            self.scale, D, "GaussianPrior scale"
        )


@dataclasses.dataclass(frozen=True)
class BoxPrior(_ContinuousPrior):
    """Uniform prior on the open box ``low_i < w_i < high_i`` (SPEC 4).

    Sampled through ``w = low + (high - low) sigmoid(z)`` (with its log-Jacobian), so the
    gradient samplers never step outside the box.

    Attributes:
      low: scalar or ``[D]``.
      high: scalar or ``[D]``, each ``> low``.
    """

    low: Any = -2.5
    high: Any = 1.5
    kind = "box"

    def __post_init__(self):
        lo = _as_vector(self.low, "BoxPrior low")
        hi = _as_vector(self.high, "BoxPrior high")
        object.__setattr__(self, "low", lo)
        object.__setattr__(self, "high", hi)
        n = max(len(lo), len(hi))
        if len(lo) not in (1, n) or len(hi) not in (1, n):
            raise ValueError(f"BoxPrior low and high differ in length: {len(lo)} vs {len(hi)}")
        if np.any(np.broadcast_to(lo, (n,)) >= np.broadcast_to(hi, (n,))):
            raise ValueError(f"BoxPrior needs low < high, got low={list(lo)}, high={list(hi)}")

    def params(self, D: int):
        return _broadcast(self.low, D, "BoxPrior low"), _broadcast(self.high, D, "BoxPrior high")


@dataclasses.dataclass(frozen=True)
class DirichletSoftmaxPrior(_ContinuousPrior):
    """Dirichlet density at ``softmax(w)`` (SPEC 3 (3.11)-(3.12), continuous form), made proper.

    .. math::

        \\log p(w) = \\log \\mathrm{Dir}(\\mathrm{softmax}(w); \\alpha)
        + \\log N(\\bar w; 0, s^2), \\qquad \\bar w = \\tfrac1D \\sum_i w_i

    ``softmax`` is invariant to adding a constant to every weight, so the Dirichlet term alone
    is flat along ``(1, ..., 1)`` (improper); the Gaussian on the mean weight ``bar w`` with
    scale ``s = shift_scale`` fixes that direction. As in SPEC 3 no Jacobian of ``softmax`` is
    included: the prior of ``w`` *is* the Dirichlet density evaluated at ``softmax(w)``.

    Attributes:
      alpha: ``[D]`` (or scalar) concentrations ``> 0``; a larger ``alpha_i`` prefers feature
        ``i``.
      shift_scale: ``s > 0``.
    """

    alpha: Any = 2.0
    shift_scale: float = 1.0
    kind = "dirichlet"

    def __post_init__(self):
        a = _as_vector(self.alpha, "DirichletSoftmaxPrior alpha")
        if min(a) <= 0:
            raise ValueError(f"DirichletSoftmaxPrior alpha must be > 0, got {list(a)}")
        object.__setattr__(self, "alpha", a)
        s = float(self.shift_scale)
        if not (math.isfinite(s) and s > 0):
            raise ValueError(f"DirichletSoftmaxPrior shift_scale must be > 0, got {s!r}")
        object.__setattr__(self, "shift_scale", s)

    def params(self, D: int):
        return _broadcast(self.alpha, D, "DirichletSoftmaxPrior alpha"), np.full(
            D, self.shift_scale
        )


def default_prior() -> GaussianPrior:
    """The prior used when ``prior=None``: ``GaussianPrior(mean=0, scale=1)`` on every feature,
    weakly informative on the scale of the default value set ``W = (-2, -1, 0, 1)``."""
    return GaussianPrior(0.0, 1.0)


def _prior_log_prob(kind: str, a, b, w):
    if kind == "gaussian":
        z = (w - a) / b
        return jnp.sum(-0.5 * z * z - jnp.log(b) - 0.5 * math.log(2 * math.pi), axis=-1)
    if kind == "box":
        inside = jnp.all((w > a) & (w < b), axis=-1)
        return jnp.where(inside, -jnp.sum(jnp.log(b - a), axis=-1), -jnp.inf)
    if kind == "dirichlet":
        logx = jax.nn.log_softmax(w, axis=-1)
        dirichlet = jnp.sum((a - 1.0) * logx, -1) + gammaln(jnp.sum(a, -1)) - gammaln(a).sum(-1)
        s = b[..., 0]
        m = jnp.mean(w, axis=-1) / s
        return dirichlet - 0.5 * m * m - jnp.log(s) - 0.5 * math.log(2 * math.pi)
    raise ValueError(f"unknown prior kind {kind!r}")  # pragma: no cover


def _to_weights(kind: str, a, b, z):
    """Unconstrained ``z [..., D]`` -> ``(w [..., D], log|dw/dz| [...])``."""
    if kind == "box":
        w = a + (b - a) * jax.nn.sigmoid(z)
        logdet = jnp.sum(jnp.log(b - a) + jax.nn.log_sigmoid(z) + jax.nn.log_sigmoid(-z), axis=-1)
        return w, logdet
    return z, jnp.zeros(z.shape[:-1], z.dtype)


def _to_unconstrained(kind: str, a, b, w: np.ndarray) -> np.ndarray:
    if kind == "box":
        u = (w - a) / (b - a)
        return np.log(u) - np.log1p(-u)
    return w


def _resolve_prior(prior) -> _ContinuousPrior:
    if prior is None:
        return default_prior()
    if not isinstance(prior, _ContinuousPrior):
        raise TypeError(
            "prior must be a continuous prior (GaussianPrior, BoxPrior, DirichletSoftmaxPrior) "
            f"or None, got {type(prior).__name__}; the priors of rabrl_jax.engine.priors are for "
            "the "
            "discrete posterior"
        )
    return prior


# ----------------------------------------------------------------------------------------------
# the IRL log-density


class _IRLData(NamedTuple):
    """Array inputs of the IRL log-density (a pytree)."""

    arrays: DemoArrays
    dyn: Dynamics
    beta: jax.Array
    step_cost: jax.Array
    prior_a: jax.Array
    prior_b: jax.Array
    phi_passable: jax.Array  # [N, D] features of the passable cells (for the bound)
    bound: jax.Array  # scalar: beta * max w.phi must stay <= bound


@dataclasses.dataclass(frozen=True)
class _IRLDensity:
    """``log p(z | demos)`` in the unconstrained space: log-likelihood (SPEC 2) + log-prior +
    log-Jacobian, ``-inf`` outside the convergent region. Hashable (a jit cache key)."""

    kind: str
    st: SolveSpec
    bounded: bool

    def __call__(self, data: _IRLData, z_chain):
        z = z_chain.astype(data.beta.dtype)
        w, logdet = _to_weights(self.kind, data.prior_a, data.prior_b, z)
        lp = _prior_log_prob(self.kind, data.prior_a, data.prior_b, w) + logdet
        ok = jnp.isfinite(lp)
        if self.bounded:
            ok = ok & (data.beta * jnp.max(data.phi_passable @ w) <= data.bound)
        # never run the solver outside the convergent region: evaluate at w = 0 there (safe
        # because c > log|A| is checked) and discard the value
        w_eval = jnp.where(ok, w, jnp.zeros_like(w))
        r = reward_map(data.dyn.features, data.beta * w_eval, data.step_cost)
        ll = jnp.sum(demo_log_likelihood(r, data.arrays, data.dyn, self.st))
        ok = ok & jnp.isfinite(ll)
        out = jnp.where(ok, ll + jnp.where(ok, lp, 0.0), -jnp.inf)
        return out.astype(z_chain.dtype)

    def output(self, data: _IRLData, z):
        return _to_weights(self.kind, data.prior_a, data.prior_b, z.astype(data.beta.dtype))[0]


# ----------------------------------------------------------------------------------------------
# samplers (blackjax), one chain; vmapped over chains by _compiled


def _nuts_warmup(logdensity, key, z0, num_warmup: int):
    if num_warmup == 0:
        state = blackjax.nuts.init(z0, logdensity)
        params = {"step_size": jnp.asarray(0.1, z0.dtype), "inverse_mass_matrix": jnp.ones_like(z0)}
        return state, params
    warmup = blackjax.window_adaptation(
        blackjax.nuts,
        logdensity,
        initial_step_size=jnp.asarray(1.0, z0.dtype),
        initial_inverse_mass_matrix=jnp.ones_like(z0),
        target_acceptance_rate=_TARGET_ACCEPT["nuts"],
        adaptation_info_fn=blackjax.adaptation.base.get_filter_adapt_info_fn(),
    )
    (state, params), _ = warmup.run(key, z0, num_steps=num_warmup)
    params = {
        "step_size": jnp.asarray(params["step_size"], z0.dtype),
        "inverse_mass_matrix": jnp.asarray(params["inverse_mass_matrix"], z0.dtype),
    }
    return state, params


def _nuts_step(logdensity, key, state, params):
    state, info = blackjax.nuts(logdensity, **params).step(key, state)
    return (
        state,
        state.position,
        (info.acceptance_rate, info.is_divergent, info.num_integration_steps),
    )


def _metric_schedule(num_warmup: int) -> tuple[np.ndarray, np.ndarray]:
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


def _mala_scaled_step(kernel, logdensity, key, state, scale, step_size):
    """One MALA step in the rescaled coordinates ``u = z / scale``; ``state`` is in ``z``."""

    def ld_u(u):
        return logdensity(u * scale)

    MALAState = blackjax.mcmc.mala.MALAState
    u_state = MALAState(state.position / scale, state.logdensity, state.logdensity_grad * scale)
    u_state, info = kernel(key, u_state, ld_u, step_size)
    new = MALAState(u_state.position * scale, u_state.logdensity, u_state.logdensity_grad / scale)
    return new, info


def _mala_warmup(logdensity, key, z0, num_warmup: int):
    """MALA warm-up: the step size by blackjax's dual averaging throughout, and a diagonal
    preconditioner (per-coordinate scales) from blackjax's Welford estimator over doubling
    windows (:func:`_metric_schedule`); both restart after each window."""
    D = z0.shape[-1]
    da_init, da_update, da_final = blackjax.adaptation.step_size.dual_averaging_adaptation(
        _TARGET_ACCEPT["mala"]
    )
    w_init, w_update, w_final = blackjax.adaptation.mass_matrix.welford_algorithm(True)
    kernel = blackjax.mala.build_kernel()
    ones = jnp.ones_like(z0)
    init_step = jnp.asarray(0.1, z0.dtype)
    state = blackjax.mala.init(z0, logdensity)
    if num_warmup == 0:
        return state, {"step_size": init_step, "scale": ones}
    collect, end = _metric_schedule(num_warmup)

    def wf_zero():
        wf = w_init(D)
        return type(wf)(wf.mean.astype(z0.dtype), wf.m2.astype(z0.dtype), jnp.asarray(0))

    def body(carry, xs):
        st, da, wf, scale = carry
        k, col, fin = xs
        step = jnp.exp(da.log_step_size).astype(z0.dtype)
        st, info = _mala_scaled_step(kernel, logdensity, k, st, scale, step)
        da = da_update(da, info.acceptance_rate)
        wf = jax.lax.cond(col, lambda: w_update(wf, st.position), lambda: wf)

        def new_window():
            var, n, _ = w_final(wf)
            # shrink towards a small multiple of the identity, as Stan does for its metric
            var = (n / (n + 5.0)) * var + 1e-3 * (5.0 / (n + 5.0))
            return da_init(jnp.asarray(1.0, z0.dtype)), wf_zero(), jnp.sqrt(var).astype(z0.dtype)

        da, wf, scale = jax.lax.cond(fin, new_window, lambda: (da, wf, scale))
        return (st, da, wf, scale), None

    (state, da, _, scale), _ = jax.lax.scan(
        body,
        (state, da_init(init_step), wf_zero(), ones),
        (jax.random.split(key, num_warmup), jnp.asarray(collect), jnp.asarray(end)),
    )
    return state, {"step_size": jnp.asarray(da_final(da), z0.dtype), "scale": scale}


def _mala_step(logdensity, key, state, params):
    kernel = blackjax.mala.build_kernel()
    state, info = _mala_scaled_step(
        kernel, logdensity, key, state, params["scale"], params["step_size"]
    )
    one = jnp.ones((), jnp.int32)
    return state, state.position, (info.acceptance_rate, jnp.zeros((), bool), one)


def _coordinate_step(scale, i):
    """Symmetric proposal moving coordinate ``i`` only: ``z_i + scale_i * N(0, 1)``."""

    def random_step(key, position):
        eps = jax.random.normal(key, (), position.dtype) * scale[i]
        return jnp.zeros_like(position).at[i].set(eps)

    return random_step


def _rwm_sweep(logdensity, key, state, scale):
    """One systematic sweep over the coordinates; returns per-coordinate acceptance."""
    kernel = blackjax.additive_step_random_walk.build_kernel()
    D = state.position.shape[-1]

    def body(st, xs):
        i, k = xs
        st, info = kernel(k, st, logdensity, _coordinate_step(scale, i))
        return st, info.acceptance_rate

    return jax.lax.scan(body, state, (jnp.arange(D), jax.random.split(key, D)))


def _rwm_warmup(logdensity, key, z0, num_warmup: int):
    da_init, da_update, da_final = blackjax.adaptation.step_size.dual_averaging_adaptation(
        _TARGET_ACCEPT["rwm"]
    )
    D = z0.shape[-1]
    state = blackjax.additive_step_random_walk.init(z0, logdensity)
    init_scale = jnp.full((D,), 0.5, z0.dtype)
    if num_warmup == 0:
        return state, {"step_size": init_scale}
    da0 = jax.vmap(da_init)(init_scale)

    def body(carry, k):
        st, da = carry
        st, acc = _rwm_sweep(logdensity, k, st, jnp.exp(da.log_step_size).astype(z0.dtype))
        return (st, jax.vmap(da_update)(da, acc)), None

    (state, da), _ = jax.lax.scan(body, (state, da0), jax.random.split(key, num_warmup))
    return state, {"step_size": jax.vmap(da_final)(da).astype(z0.dtype)}


def _rwm_step(logdensity, key, state, params):
    state, acc = _rwm_sweep(logdensity, key, state, params["step_size"])
    D = state.position.shape[-1]
    return state, state.position, (jnp.mean(acc), jnp.zeros((), bool), jnp.asarray(D, jnp.int32))


_KERNELS = {
    "nuts": (_nuts_warmup, _nuts_step),
    "mala": (_mala_warmup, _mala_step),
    "rwm": (_rwm_warmup, _rwm_step),
}


@functools.lru_cache(maxsize=64)
def _compiled(density, sampler: str, num_warmup: int):
    """jitted, chain-vmapped ``(logdensity, warmup, sample_chunk)`` for a hashable density
    ``density(data, z)`` with a method ``density.output(data, z)`` giving what is recorded per
    sample (the jit cache is shared by calls with equal densities: bound methods compare their
    ``self`` by identity, so the density object itself is the key)."""
    warm, step = _KERNELS[sampler]

    def logdensity_many(z, data):
        return jax.vmap(lambda zz: density(data, zz))(z)

    def warmup_one(key, z0, data):
        return warm(functools.partial(density, data), key, z0, num_warmup)

    def chunk_one(keys, state, params, data):
        ld = functools.partial(density, data)

        def body(st, k):
            st, z, (acc, div, nsteps) = step(ld, k, st, params)
            return st, (density.output(data, z), st.logdensity, acc, div, nsteps)

        return jax.lax.scan(body, state, keys)

    return (
        jax.jit(logdensity_many),
        jax.jit(jax.vmap(warmup_one, in_axes=(0, 0, None))),
        jax.jit(jax.vmap(chunk_one, in_axes=(0, 0, 0, None))),
    )


# ----------------------------------------------------------------------------------------------
# results


class MCMCDiagnostics(NamedTuple):
    """Convergence and cost diagnostics of an MCMC run.

    Attributes:
      rhat: ``[D]`` rank-normalised split R-hat (``blackjax.rhat``, Vehtari et al. 2021).
      ess_bulk: ``[D]`` bulk effective sample size over all chains (``blackjax.ess_bulk``).
      divergences: ``[C]`` divergent transitions per chain (NUTS; 0 for the others).
      acceptance_rate: ``[C]`` mean acceptance probability per chain.
      step_size: ``[C]`` adapted step size (``[C, D]`` proposal scales for ``"rwm"``).
      grad_evals: ``[C]`` log-density evaluations during sampling (leapfrog steps for NUTS,
        one per sample for MALA, ``D`` per sample for RWM).
      warmup_seconds: wall time of the warm-up (includes its compilation).
      compile_seconds: compilation time of the sampling loop.
      sampling_seconds: wall time of sampling after compilation.
    """

    rhat: np.ndarray
    ess_bulk: np.ndarray
    divergences: np.ndarray
    acceptance_rate: np.ndarray
    step_size: np.ndarray
    grad_evals: np.ndarray
    warmup_seconds: float
    compile_seconds: float
    sampling_seconds: float


def _bin_edges(values: np.ndarray) -> np.ndarray:
    """``[K - 1]`` interior edges (midpoints between consecutive centres)."""
    return 0.5 * (values[1:] + values[:-1])


def _check_bins(bins) -> np.ndarray:
    v = np.asarray(DEFAULT_BIN_VALUES if bins is None else bins, dtype=np.float64).ravel()
    if v.size < 2:
        raise ValueError(f"bins needs at least 2 bin centres, got {v.tolist()}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"bins must be finite, got {v.tolist()}")
    if np.any(np.diff(v) <= 0):
        raise ValueError(f"bins must be strictly increasing bin centres, got {v.tolist()}")
    v.setflags(write=False)
    return v


@jax.jit
def _rhat_ess(x):
    return blackjax.rhat(x, chain_axis=0, sample_axis=1), blackjax.ess_bulk(
        x, chain_axis=0, sample_axis=1
    )


def _diagnose(samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(rhat [D], ess_bulk [D])`` of ``samples [C, S, D]`` with blackjax's rank-normalised
    split R-hat and bulk ESS (NaN with fewer than 4 samples per chain)."""
    C, S, D = samples.shape
    if S < 4:
        nan = np.full(D, np.nan)
        return nan, nan
    x = jnp.asarray(samples, jnp.float64 if jax.config.jax_enable_x64 else jnp.float32)
    rhat, ess = _rhat_ess(x)
    return np.asarray(rhat, np.float64).reshape(D), np.asarray(ess, np.float64).reshape(D)


def _warning_list(rhat, ess, divergences, min_ess: float, max_rhat: float) -> tuple[str, ...]:
    out = []
    bad = np.flatnonzero(~(rhat <= max_rhat))
    if bad.size:
        out.append(
            f"R-hat above {max_rhat} for feature(s) {bad.tolist()} (max "
            f"{np.nanmax(rhat) if np.any(np.isfinite(rhat)) else float('nan'):.3f}): the chains "
            "have not mixed; run longer (num_warmup, num_samples) or check the model"
        )
    low = np.flatnonzero(~(ess >= min_ess))
    if low.size:
        out.append(
            f"bulk ESS below {min_ess:g} for feature(s) {low.tolist()} (min "
            f"{np.nanmin(ess) if np.any(np.isfinite(ess)) else float('nan'):.0f}): Monte Carlo "
            "error is large; draw more samples"
        )
    nd = int(np.sum(divergences))
    if nd:
        out.append(
            f"{nd} divergent transition(s): the sampler may be biased near sharp edges of the "
            "posterior (e.g. the step-cost convergence bound or a box prior)"
        )
    return tuple(out)


@dataclasses.dataclass(frozen=True, eq=False)
class MCMCResult:
    """Samples of a continuous posterior and what SPEC 5 selects from them.

    Provides the same ``marginals()`` / ``values`` interface as :class:`rabrl_jax.Posterior`,
    so :func:`rabrl_jax.risk_averse_weights` and :func:`rabrl_jax.select_weights` work on it.

    Attributes:
      samples: ``[C, S, D]`` weight samples (chains, samples, features), float64.
      log_density: ``[C, S]`` unnormalised log-posterior of each sample (in the sampler's
        unconstrained space, i.e. including the log-Jacobian for a box prior).
      values: ``[K]`` bin centres (default ``W = (-2, -1, 0, 1)``).
      diagnostics: :class:`MCMCDiagnostics`.
      warnings: messages for R-hat above ``max_rhat``, bulk ESS below ``min_ess``, and
        divergences; empty when all is well.
      sampler: ``"nuts"``, ``"mala"`` or ``"rwm"`` (or ``"given"`` for :meth:`from_samples`).
      beta: demonstrator confidence (``None`` outside :func:`mcmc_posterior`).
      step_cost: the step cost ``c`` used (``None`` outside :func:`mcmc_posterior`).
      prior: the continuous prior (``None`` outside :func:`mcmc_posterior`).
      min_ess, max_rhat: the warning thresholds.
    """

    samples: np.ndarray
    log_density: np.ndarray
    values: np.ndarray
    diagnostics: MCMCDiagnostics
    warnings: tuple[str, ...]
    sampler: str = "given"
    beta: float | None = None
    step_cost: float | None = None
    prior: Any = None
    min_ess: float = 400.0
    max_rhat: float = 1.01

    @classmethod
    def from_samples(
        cls, samples, *, bins=None, min_ess: float | None = None, max_rhat: float = 1.01
    ) -> MCMCResult:
        """Wrap given samples ``[C, S, D]`` (``[S, D]`` is one chain) with diagnostics.

        Raises:
          ValueError: on a wrong shape, non-finite samples or bad bins.
        """
        x = np.asarray(samples, np.float64)
        if x.ndim == 2:
            x = x[None]
        if x.ndim != 3 or min(x.shape) < 1:
            raise ValueError(f"samples must have shape [C, S, D], got {np.shape(samples)}")
        if not np.all(np.isfinite(x)):
            raise ValueError("samples contain NaN or inf")
        values = _check_bins(bins)
        C = x.shape[0]
        min_ess = 100.0 * C if min_ess is None else float(min_ess)
        rhat, ess = _diagnose(x)
        zeros = np.zeros(C)
        diag = MCMCDiagnostics(rhat, ess, zeros.astype(int), zeros, zeros, zeros, 0.0, 0.0, 0.0)
        warns = _warning_list(rhat, ess, diag.divergences, min_ess, max_rhat)
        x.setflags(write=False)
        return cls(
            x, np.zeros(x.shape[:2]), values, diag, warns, min_ess=min_ess, max_rhat=max_rhat
        )

    @property
    def num_chains(self) -> int:
        return self.samples.shape[0]

    @property
    def num_samples(self) -> int:
        """Samples per chain."""
        return self.samples.shape[1]

    @property
    def num_features(self) -> int:
        return self.samples.shape[2]

    @property
    def flat_samples(self) -> np.ndarray:
        """``[C * S, D]`` all chains pooled."""
        return self.samples.reshape(-1, self.num_features)

    @property
    def ok(self) -> bool:
        """No warnings."""
        return not self.warnings

    def marginals(self) -> np.ndarray:
        """``[D, K]`` histogram of each feature's samples on the bins (SPEC 4-5).

        Bin ``k`` is centred on ``values[k]``; edges are the midpoints between centres, and the
        end bins are open (a sample below ``values[0]`` counts in the first bin, one above
        ``values[-1]`` in the last). A sample exactly on an edge counts in the upper bin.
        """
        x = self.flat_samples
        idx = np.searchsorted(_bin_edges(self.values), x, side="right")  # [N, D] in 0..K-1
        K = self.values.size
        counts = np.stack([np.bincount(idx[:, i], minlength=K) for i in range(x.shape[1])])
        return counts / x.shape[0]

    def entropy(self) -> np.ndarray:
        """``[D]`` normalised Shannon entropy of the histogram marginals (3.14), in ``[0, 1]``."""
        return selection.normalized_entropy(self.marginals())

    def mean(self) -> np.ndarray:
        """``[D]`` posterior mean (sample mean over all chains)."""
        return self.flat_samples.mean(0)

    def std(self) -> np.ndarray:
        """``[D]`` posterior standard deviation of the samples."""
        x = self.flat_samples
        return x.std(0, ddof=1) if x.shape[0] > 1 else np.zeros(self.num_features)

    def credible_interval(self, prob: float = 0.9) -> np.ndarray:
        """``[D, 2]`` equal-tailed credible interval ``(lower, upper)`` per feature."""
        p = float(prob)
        if not (0.0 < p < 1.0):
            raise ValueError(f"prob must be in (0, 1), got {prob!r}")
        q = np.quantile(self.flat_samples, [0.5 - p / 2, 0.5 + p / 2], axis=0)
        return q.T

    def mcse_mean(self) -> np.ndarray:
        """``[D]`` Monte Carlo standard error of :meth:`mean`: ``std / sqrt(bulk ESS)``."""
        return self.std() / np.sqrt(np.maximum(self.diagnostics.ess_bulk, 1.0))

    def risk_averse_weights(self, epsilon) -> np.ndarray:
        """Risk-averse weights (SPEC 5) from the samples: per feature, the lowest bin centre if
        the histogram entropy is ``>= 1 - epsilon``, else the *sample* mean.

        Same as :func:`rabrl_jax.risk_averse_weights` on this object.

        Returns:
          ``[D]`` for a scalar ``epsilon``, ``[E, D]`` for an array.
        """
        return selection.risk_averse_weights(self, epsilon)

    def ess_per_second(self) -> float:
        """Minimum bulk ESS over features divided by the sampling wall time (after
        compilation); ``nan`` without timing."""
        s = self.diagnostics.sampling_seconds
        return float(np.min(self.diagnostics.ess_bulk) / s) if s > 0 else float("nan")

    def summary(self, feature_names=None, prob: float = 0.9) -> str:
        """A self-contained plain-text report: run settings, a per-feature table (mean, sd,
        credible interval, R-hat, bulk ESS, histogram entropy, marginal over the bins), and
        any warnings, each on a line starting with ``WARNING``."""
        D = self.num_features
        names = [f"w{i}" for i in range(D)] if feature_names is None else list(feature_names)
        if len(names) != D:
            raise ValueError(f"feature_names has {len(names)} names for {D} features")
        d = self.diagnostics
        lines = [
            f"MCMC posterior ({self.sampler}): {self.num_chains} chains x {self.num_samples} "
            f"samples, D = {D}"
            + (f", beta = {self.beta:g}" if self.beta is not None else "")
            + (f", step cost = {self.step_cost:.4g}" if self.step_cost is not None else ""),
        ]
        if self.prior is not None:
            lines.append(f"prior: {self.prior!r}")
        acc = ", ".join(f"{a:.2f}" for a in np.atleast_1d(d.acceptance_rate))
        lines.append(
            f"acceptance per chain: {acc}; divergences: {int(np.sum(d.divergences))}; "
            f"warm-up {d.warmup_seconds:.2f} s, sampling {d.sampling_seconds:.2f} s "
            f"(+{d.compile_seconds:.2f} s compile)"
        )
        if d.sampling_seconds > 0:
            lines.append(
                f"min bulk ESS per second (after compilation): {self.ess_per_second():.1f}"
            )
        bins = " ".join(f"{v:g}" for v in self.values)
        lines.append(f"bins centred on: {bins}")
        lo_name, hi_name = f"{50 - 50 * prob:g}%", f"{50 + 50 * prob:g}%"
        w = max(8, max(len(n) for n in names))
        header = (
            f"{'feature':<{w}} {'mean':>8} {'sd':>8} {lo_name:>8} {hi_name:>8} {'R-hat':>7} "
            f"{'ESS':>8} {'entropy':>8}  marginal"
        )
        lines.append(header)
        lines.append("-" * len(header))
        mean, sd, ci = self.mean(), self.std(), self.credible_interval(prob)
        marg, ent = self.marginals(), self.entropy()
        for i in range(D):
            m = " ".join(f"{p:.2f}" for p in marg[i])
            lines.append(
                f"{names[i]:<{w}} {mean[i]:>8.3f} {sd[i]:>8.3f} {ci[i, 0]:>8.3f} {ci[i, 1]:>8.3f} "
                f"{d.rhat[i]:>7.3f} {d.ess_bulk[i]:>8.0f} {ent[i]:>8.3f}  [{m}]"
            )
        if self.warnings:
            for msg in self.warnings:
                lines.append(f"WARNING: {msg}")
        else:
            lines.append(
                f"convergence: ok (R-hat <= {self.max_rhat}, bulk ESS >= {self.min_ess:g})"
            )
        return "\n".join(lines)

    def __repr__(self) -> str:
        return (
            f"MCMCResult(sampler={self.sampler!r}, chains={self.num_chains}, "
            f"samples={self.num_samples}, D={self.num_features}, warnings={len(self.warnings)})"
        )


# ----------------------------------------------------------------------------------------------
# drivers


def _check_counts(num_chains, num_samples, num_warmup) -> tuple[int, int, int]:
    for name, v, lo in (
        ("num_chains", num_chains, 1),
        ("num_samples", num_samples, 1),
        ("num_warmup", num_warmup, 0),
    ):
        if isinstance(v, bool) or int(v) != v or v < lo:
            raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
    return int(num_chains), int(num_samples), int(num_warmup)


def _check_sampler(sampler) -> str:
    if sampler not in SAMPLERS:
        raise ValueError(f"sampler must be one of {SAMPLERS}, got {sampler!r}")
    return sampler


def _check_key(key) -> jax.Array:
    if key is None:
        raise ValueError("key is required: pass an explicit PRNG key, e.g. jax.random.key(0)")
    key = jnp.asarray(key) if not isinstance(key, jax.Array) else key
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return key
    if key.shape == (2,) and key.dtype == jnp.uint32:
        return jax.random.wrap_key_data(key)
    raise ValueError(f"key must be a PRNG key (jax.random.key(seed)), got {key!r}")


def _run(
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
    """Warm up and sample ``C`` chains; returns ``(outputs [C,S,D], logdensity [C,S], info)``."""
    C = z0.shape[0]
    ld_many, warm, chunk = _compiled(density, sampler, num_warmup)
    k_warm, k_sample = jax.random.split(key)
    z0j = jnp.asarray(z0, dtype)
    t0 = time.perf_counter()
    states, params = warm(jax.random.split(k_warm, C), z0j, data)
    jax.block_until_ready(states)
    warmup_seconds = time.perf_counter() - t0
    keys = jax.vmap(lambda k: jax.random.split(k, num_samples))(jax.random.split(k_sample, C))
    n_chunks = 10 if (progress and num_samples >= 10) else 1
    size = -(-num_samples // n_chunks)
    bounds = [(s, min(s + size, num_samples)) for s in range(0, num_samples, size)]
    t0 = time.perf_counter()
    compiled = {}
    for a, b in bounds:
        if b - a not in compiled:
            compiled[b - a] = _aot(chunk, keys[:, a:b], states, params, data)
    compile_seconds = time.perf_counter() - t0
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=num_samples, unit="sample", desc=f"mcmc ({sampler}, {C} chains)")
    outs = []
    t0 = time.perf_counter()
    try:
        for a, b in bounds:
            states, out = compiled[b - a](keys[:, a:b], states, params, data)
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
    )
    return np.asarray(w, np.float64), np.asarray(ld, np.float64), info, ld_many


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


def _initial_positions(init, C: int, D: int, centre: np.ndarray, key, jitter: float):
    """``[C, D]`` float64 initial positions (weight space)."""
    if init is None:
        noise = np.asarray(jax.random.normal(key, (C, D), jnp.float32), np.float64)
        return centre[None] + jitter * noise, True
    x = np.asarray(init, np.float64)
    if x.ndim == 1:
        x = np.broadcast_to(x, (C, x.shape[0]))
    if x.shape != (C, D):
        raise ValueError(
            f"initial_position must have shape [D] = [{D}] or [num_chains, D] = [{C}, {D}], "
            f"got {np.shape(init)}"
        )
    if not np.all(np.isfinite(x)):
        bad = np.argwhere(~np.isfinite(x))[0]
        raise ValueError(
            f"initial position is not finite (chain {bad[0]}, feature {bad[1]}: "
            f"{x[bad[0], bad[1]]})"
        )
    return x.copy(), False


def _make_result(w, ld, info, values, sampler, min_ess, max_rhat, **extra) -> MCMCResult:
    rhat, ess = _diagnose(w)
    diag = MCMCDiagnostics(
        rhat,
        ess,
        info["divergences"],
        info["acceptance_rate"],
        info["step_size"],
        info["grad_evals"],
        info["warmup_seconds"],
        info["compile_seconds"],
        info["sampling_seconds"],
    )
    warns = _warning_list(rhat, ess, diag.divergences, min_ess, max_rhat)
    for msg in warns:
        warnings.warn(f"MCMC ({sampler}): {msg}", RuntimeWarning, stacklevel=3)
    w.setflags(write=False)
    ld.setflags(write=False)
    return MCMCResult(
        w, ld, values, diag, warns, sampler, min_ess=min_ess, max_rhat=max_rhat, **extra
    )


def sample_log_density(
    logdensity_fn,
    initial_position,
    *,
    key,
    sampler: str = "nuts",
    num_samples: int = 1000,
    num_warmup: int = 500,
    bins=None,
    dtype=jnp.float32,
    min_ess: float | None = None,
    max_rhat: float = 1.01,
    progress: bool = False,
) -> MCMCResult:
    """Sample any log-density on ``R^D`` with the samplers of :func:`mcmc_posterior`.

    Args:
      logdensity_fn: ``f(w [D]) -> scalar``, jit-able (and differentiable for NUTS/MALA). Pass
        the same function object again to reuse the compiled sampler.
      initial_position: ``[C, D]`` one start per chain (``C`` = number of chains).
      key: PRNG key; the same key gives the same samples.
      sampler, num_samples, num_warmup, bins, min_ess, max_rhat, progress: as in
        :func:`mcmc_posterior`.
      dtype: float32 (default) or float64 positions.

    Returns:
      :class:`MCMCResult` (``beta``, ``step_cost`` and ``prior`` are ``None``).

    Raises:
      ValueError: on zero chains, non-finite initial positions or ones where the log-density
        is ``-inf``/NaN, a bad sampler name or counts.
    """
    sampler = _check_sampler(sampler)
    key = _check_key(key)
    x = np.asarray(initial_position, np.float64)
    if x.ndim != 2:
        raise ValueError(f"initial_position must have shape [C, D], got {x.shape}")
    C, num_samples, num_warmup = _check_counts(x.shape[0], num_samples, num_warmup)
    z0, _ = _initial_positions(x, C, x.shape[1], None, None, 0.0)
    values = _check_bins(bins)
    dtype = jnp.dtype(dtype)
    density = _UserDensity(logdensity_fn, dtype)
    ld0 = np.asarray(jax.jit(jax.vmap(logdensity_fn))(jnp.asarray(z0, dtype)))
    if not np.all(np.isfinite(ld0)):
        c = int(np.flatnonzero(~np.isfinite(ld0))[0])
        raise ValueError(f"the log-density is {ld0[c]} at the initial position of chain {c}")
    w, ld, info, _ = _run(
        density,
        (),
        z0,
        key,
        sampler=sampler,
        num_samples=num_samples,
        num_warmup=num_warmup,
        dtype=_chain_dtype(),
        progress=progress,
    )
    min_ess = 100.0 * C if min_ess is None else float(min_ess)
    return _make_result(w, ld, info, values, sampler, min_ess, max_rhat)


@dataclasses.dataclass(frozen=True)
class _UserDensity:
    """A user log-density ``fn(w)`` evaluated in ``dtype``; hashable by ``fn`` identity."""

    fn: Any
    dtype: Any

    def __call__(self, data, z):
        return jnp.asarray(self.fn(z.astype(self.dtype))).astype(z.dtype)

    def output(self, data, z):
        return z


def _chain_dtype():
    """Dtype of the chains' state: float64 when ``jax_enable_x64`` is on (blackjax's adaptation
    mixes in float64 constants then), else float32. The log-density itself runs in the map's
    (or the given) dtype."""
    return jnp.float64 if jax.config.jax_enable_x64 else jnp.float32


def mcmc_posterior(
    mdp: GridMDP,
    demos,
    *,
    beta: float,
    prior=None,
    step_cost: float | None = None,
    num_chains: int = 4,
    num_samples: int = 1000,
    num_warmup: int = 500,
    key=None,
    sampler: str = "nuts",
    bins=None,
    options: SolverOptions | None = None,
    progress: bool = False,
    initial_position=None,
    min_ess: float | None = None,
    max_rhat: float = 1.01,
) -> MCMCResult:
    """Sample the continuous posterior ``p(w | demos)`` over ``w in R^D`` (SPEC 4).

    ``log p(w | D) = sum_i log P(xi_i | w) + log p(w)``, the log-likelihood of SPEC 2 (its
    gradient is feature matching, computed by the adjoint ``custom_vjp`` of
    :func:`rabrl_jax.engine.mdp.demo_log_likelihood`). All chains run in one ``vmap``; warm-up and
    sampling are jit-compiled once per configuration and reused by later calls.

    Args:
      mdp: the grid.
      demos: a :class:`rabrl_jax.Demonstration` or a sequence of them.
      beta: demonstrator confidence ``>= 0``.
      prior: :class:`GaussianPrior`, :class:`BoxPrior` or :class:`DirichletSoftmaxPrior`;
        ``None`` is :func:`default_prior`, ``GaussianPrior(0, 1)``.
      step_cost: ``c``; ``None`` uses :func:`rabrl_jax.default_step_cost` for the bin values
        (recorded on the result). With ``discount = 1`` it must exceed ``log |A|``.
      num_chains: ``C >= 1``.
      num_samples: samples per chain after warm-up.
      num_warmup: warm-up (adaptation) steps per chain, discarded.
      key: a PRNG key (required); the same key gives the same samples.
      sampler: ``"nuts"`` (default), ``"mala"`` or ``"rwm"`` (see the module docstring).
      bins: bin centres for the histogram marginals; ``None`` is ``W = (-2, -1, 0, 1)``.
      options: :class:`rabrl_jax.SolverOptions`. ``horizon=K`` differentiates through ``K``
        sweeps instead of the adjoint (slower; see :data:`GRADIENT_FIGURES`).
      progress: show a progress bar over samples (sampling runs in 10 chunks).
      initial_position: ``[D]`` or ``[C, D]`` weights to start from; ``None`` starts every
        chain at the prior's centre plus ``N(0, 0.1^2)`` jitter in the sampler's space.
      min_ess: warn when a feature's bulk ESS is below this; ``None`` is ``100 * num_chains``.
      max_rhat: warn when a feature's R-hat exceeds this (default 1.01).

    Returns:
      :class:`MCMCResult` with ``samples [C, S, D]``.

    Raises:
      ValueError: zero chains, a bad sampler name or counts, non-finite initial positions, an
        initial position outside the prior's support or outside the convergent region of the
        step cost, a prior of the wrong size, a step cost that lets no weight converge.
      TypeError: a discrete prior from :mod:`rabrl_jax.engine.priors`.
    """
    from rabrl_jax.engine.posterior import default_step_cost
    from rabrl_jax.engine.validation import check_beta

    sampler = _check_sampler(sampler)
    C, num_samples, num_warmup = _check_counts(num_chains, num_samples, num_warmup)
    key = _check_key(key)
    beta = check_beta(beta)
    prior = _resolve_prior(prior)
    values = _check_bins(bins)
    D = mdp.num_features
    a, b = prior.params(D)
    st = mdp.static(options)
    c = default_step_cost(mdp, values, beta) if step_cost is None else float(step_cost)
    if not math.isfinite(c):
        raise ValueError(f"step_cost must be finite, got {step_cost!r}")
    bounded = st.discount == 1.0
    log_a = math.log(mdp.num_actions)
    bound = c - log_a - BOUND_MARGIN
    if bounded and bound <= 0:
        raise ValueError(
            f"step_cost {c:.4g} is too small: with discount 1 soft value iteration needs "
            f"c > log|A| + {BOUND_MARGIN} = {log_a + BOUND_MARGIN:.4g} even at w = 0 (SPEC 2)"
        )
    arrays = demo_arrays(mdp, demos)
    k_init, k_run = jax.random.split(key)
    z_centre = _to_unconstrained(prior.kind, a, b, prior.default_position(D))
    x0, jittered = _initial_positions(initial_position, C, D, z_centre, k_init, 0.1)
    if jittered:
        w0 = a + (b - a) / (1.0 + np.exp(-x0)) if prior.kind == "box" else x0.copy()
    else:
        w0 = x0
        outside = ~prior.in_support(w0)
        if outside.any():
            ch = int(np.flatnonzero(outside)[0])
            raise ValueError(
                f"initial position of chain {ch}, {w0[ch].tolist()}, is outside the support of "
                f"the prior {prior!r}"
            )
        x0 = _to_unconstrained(prior.kind, a, b, w0)
    phi = mdp.features_np[mdp.passable_np]
    if bounded:
        over = beta * np.max(w0 @ phi.T, axis=1) > bound
        if over.any():
            ch = int(np.flatnonzero(over)[0])
            raise ValueError(
                f"initial position of chain {ch}, {w0[ch].tolist()}, is outside the convergent "
                f"region beta * max_s w.phi(s) <= c - log|A| - {BOUND_MARGIN} = {bound:.4g} "
                f"(SPEC 2): start lower or raise step_cost"
            )
    dt = mdp.dtype
    data = _IRLData(
        arrays,
        mdp.dynamics,
        jnp.asarray(beta, dt),
        jnp.asarray(c, dt),
        jnp.asarray(a, dt),
        jnp.asarray(b, dt),
        jnp.asarray(phi, dt),
        jnp.asarray(bound, dt),
    )
    density = _IRLDensity(prior.kind, st, bounded)
    ld_many = _compiled(density, sampler, num_warmup)[0]
    ld0 = np.asarray(ld_many(jnp.asarray(x0, _chain_dtype()), data))
    if not np.all(np.isfinite(ld0)):
        ch = int(np.flatnonzero(~np.isfinite(ld0))[0])
        raise ValueError(
            f"the log-posterior is {ld0[ch]} at the initial position of chain {ch} "
            f"({w0[ch].tolist()}): a demonstration is impossible there or the prior excludes it"
        )
    w, ld, info, _ = _run(
        density,
        data,
        x0,
        k_run,
        sampler=sampler,
        num_samples=num_samples,
        num_warmup=num_warmup,
        dtype=_chain_dtype(),
        progress=progress,
    )
    min_ess = 100.0 * C if min_ess is None else float(min_ess)
    return _make_result(
        w, ld, info, values, sampler, min_ess, max_rhat, beta=beta, step_cost=c, prior=prior
    )
