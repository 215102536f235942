"""The MCMC drivers: :func:`mcmc_posterior` (the IRL posterior, §4) and
:func:`sample_log_density` (any log-density on ``R^D``)."""

from __future__ import annotations

import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from rabrl_jax.engine.budget import ExecutionSettings
from rabrl_jax.engine.mcmc.chains import SAMPLERS, chain_dtype, compiled, run_chains
from rabrl_jax.engine.mcmc.density import BOUND_MARGIN, IRLData, IRLDensity, UserDensity
from rabrl_jax.engine.mcmc.diagnostics import check_bins, diagnose, warning_list
from rabrl_jax.engine.mcmc.result import MCMCDiagnostics, MCMCResult
from rabrl_jax.engine.mdp import GridMDP, SolverOptions, demo_arrays, device_array
from rabrl_jax.engine.mdp.evaluate import warn_precision, warn_unconverged
from rabrl_jax.engine.mdp.spec import static_spec, tol_argument
from rabrl_jax.engine.priors.continuous import resolve_continuous
from rabrl_jax.engine.reward_space import default_step_cost
from rabrl_jax.engine.validation import check_beta

__all__ = ["mcmc_posterior", "sample_log_density"]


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


def _initial_positions(init, C: int, D: int, centre, key, jitter: float):
    """``([C, D] float64 initial positions, jittered)``: ``centre + jitter * N(0, 1)`` when
    ``init`` is ``None`` (in the sampler's space), else ``init`` checked and broadcast."""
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
            f"initial position is not finite (chain {int(bad[0])}, feature {int(bad[1])}: "
            f"{float(x[bad[0], bad[1]])})"
        )
    return x.copy(), False


def _make_result(w, ld, info, values, sampler, min_ess, max_rhat, **extra) -> MCMCResult:
    rhat, ess = diagnose(w)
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
    warns = warning_list(rhat, ess, diag.divergences, min_ess, max_rhat)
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
    values = check_bins(bins)
    dtype = jnp.dtype(dtype)
    density = UserDensity(logdensity_fn, dtype)
    ld0 = np.asarray(jax.jit(jax.vmap(logdensity_fn))(jnp.asarray(z0, dtype)))
    if not np.all(np.isfinite(ld0)):
        c = int(np.flatnonzero(~np.isfinite(ld0))[0])
        raise ValueError(f"the log-density is {ld0[c]} at the initial position of chain {c}")
    w, ld, info = run_chains(
        density,
        (),
        z0,
        key,
        sampler=sampler,
        num_samples=num_samples,
        num_warmup=num_warmup,
        dtype=chain_dtype(),
        progress=progress,
    )
    min_ess = 100.0 * C if min_ess is None else float(min_ess)
    return _make_result(w, ld, info, values, sampler, min_ess, max_rhat)


def _convergence_bound(mdp: GridMDP, c: float, step_cost, bounded: bool) -> float:
    """``c - log|A| - BOUND_MARGIN``, the bound on ``beta * max_s w . phi(s)`` (§2)."""
    if not math.isfinite(c):
        raise ValueError(f"step_cost must be finite, got {step_cost!r}")
    log_a = math.log(mdp.num_actions)
    bound = c - log_a - BOUND_MARGIN
    if bounded and bound <= 0:
        raise ValueError(
            f"step_cost {c:.4g} is too small: with discount 1 soft value iteration needs "
            f"c > log|A| + {BOUND_MARGIN} = {log_a + BOUND_MARGIN:.4g} even at w = 0 (§2)"
        )
    return bound


def _start(prior, initial_position, C, D, key, phi, beta, bound, bounded):
    """``(x0 [C, D] unconstrained, w0 [C, D] weights)`` of the chains, checked against the
    prior's support and the convergent region."""
    z_centre = prior.to_unconstrained(prior.default_position(D))
    x0, jittered = _initial_positions(initial_position, C, D, z_centre, key, 0.1)
    if jittered:
        w0 = prior.to_weights(x0)
    else:
        w0 = x0
        outside = ~prior.in_support(w0)
        if outside.any():
            ch = int(np.flatnonzero(outside)[0])
            raise ValueError(
                f"initial position of chain {ch}, {w0[ch].tolist()}, is outside the support of "
                f"the prior {prior!r}"
            )
        x0 = prior.to_unconstrained(w0)
    if bounded:
        over = beta * np.max(w0 @ phi.T, axis=1) > bound
        if over.any():
            ch = int(np.flatnonzero(over)[0])
            raise ValueError(
                f"initial position of chain {ch}, {w0[ch].tolist()}, is outside the convergent "
                f"region beta * max_s w.phi(s) <= c - log|A| - {BOUND_MARGIN} = {bound:.4g} "
                f"(§2): start lower or raise step_cost"
            )
    return x0, w0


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
    initial_position=None,
    min_ess: float | None = None,
    max_rhat: float = 1.01,
    warm_start: bool = False,
    settings: ExecutionSettings | None = None,
    **overrides,
) -> MCMCResult:
    """Sample the continuous posterior ``p(w | demos)`` over ``w in R^D`` (§4).

    ``log p(w | D) = sum_i log P(xi_i | w) + log p(w)``, the log-likelihood of §2 (its
    gradient is feature matching, computed by the adjoint ``custom_vjp`` of
    :func:`rabrl_jax.engine.mdp.demo_log_likelihood`). All chains run in one ``vmap``; warm-up and
    sampling are jit-compiled once per configuration and reused by later calls.

    Args:
      mdp: the grid.
      demos: a :class:`rabrl_jax.Demonstration` or a sequence of them.
      beta: demonstrator confidence ``>= 0``.
      prior: a :class:`rabrl_jax.priors.ContinuousPrior` (:class:`GaussianPrior`,
        :class:`BoxPrior` or :class:`DirichletSoftmaxPrior`); ``None`` is
        :func:`rabrl_jax.priors.default_prior` on the bins: uniform on the box they span, so
        that a feature without evidence keeps a uniform histogram and is flagged by the
        risk-averse selection (§5).
      step_cost: ``c``; ``None`` uses :func:`rabrl_jax.default_step_cost` for the bin values
        (recorded on the result). With ``discount = 1`` it must exceed ``log |A|``.
      num_chains: ``C >= 1``.
      num_samples: samples per chain after warm-up.
      num_warmup: warm-up (adaptation) steps per chain, discarded.
      key: a PRNG key (required); the same key gives the same samples.
      sampler: ``"nuts"`` (default), ``"mala"`` or ``"rwm"`` (see :mod:`rabrl_jax.engine.mcmc`).
      bins: bin centres for the histogram marginals; ``None`` is ``W = (-2, -1, 0, 1)``.
      options: :class:`rabrl_jax.SolverOptions`. ``horizon=K`` differentiates through ``K``
        sweeps instead of the adjoint (slower; see :data:`GRADIENT_FIGURES`).
      initial_position: ``[D]`` or ``[C, D]`` weights to start from; ``None`` starts every
        chain at the prior's centre plus ``N(0, 0.1^2)`` jitter in the sampler's space.
      min_ess: warn when a feature's bulk ESS is below this; ``None`` is ``100 * num_chains``.
      max_rhat: warn when a feature's R-hat exceeds this (default 1.01).
      warm_start: start every sampling step's value iterations from the soft values of the
        chain's position (§11.4; same fixed point, so the same posterior and, for the same
        key, the same samples to the solver's tolerance). MALA and RWM carry the values in
        their state: one solve per proposal as cold, each from the current values, the
        proposal's values kept when it is accepted. NUTS needs one extra solve per
        transition (blackjax's kernel does not return the values). Warm-up always starts
        cold. The saving is bounded by how far a change travels per sweep (one cell): on the
        64x64 benchmark a warm solve takes 80 sweeps against 96 cold (``docs/benchmarks.md``).
      settings: :class:`rabrl_jax.ExecutionSettings`; the sampler uses ``progress`` (a bar
        over samples; sampling runs in 10 chunks).
      **overrides: fields of :class:`rabrl_jax.ExecutionSettings` to replace, e.g.
        ``progress=True``.

    Returns:
      :class:`MCMCResult` with ``samples [C, S, D]``.

    Raises:
      ValueError: zero chains, a bad sampler name or counts, non-finite initial positions, an
        initial position outside the prior's support or outside the convergent region of the
        step cost, a prior of the wrong size, a step cost that lets no weight converge.
      TypeError: a discrete prior from :mod:`rabrl_jax.engine.priors`, or an execution
        setting other than ``progress``.
    """
    progress = ExecutionSettings.make(settings, what="mcmc_posterior", **overrides).only(
        "progress", "mcmc_posterior"
    )
    sampler = _check_sampler(sampler)
    C, num_samples, num_warmup = _check_counts(num_chains, num_samples, num_warmup)
    key = _check_key(key)
    beta = check_beta(beta)
    values = check_bins(bins)
    prior = resolve_continuous(prior, values)
    D = mdp.num_features
    a, b = prior.params(D)
    st = mdp.static(options)
    c = default_step_cost(mdp, values, beta) if step_cost is None else float(step_cost)
    bounded = st.discount == 1.0
    bound = _convergence_bound(mdp, c, step_cost, bounded)
    arrays = demo_arrays(mdp, demos)
    k_init, k_run = jax.random.split(key)
    phi = mdp.features_np[mdp.passable_np]
    x0, w0 = _start(prior, initial_position, C, D, k_init, phi, beta, bound, bounded)
    dt = mdp.dtype
    data = IRLData(
        arrays,
        mdp.dynamics,
        *(jnp.asarray(v, dt) for v in (beta, c, a, b, phi, bound)),
        tol=device_array(tol_argument(st, dt)),
    )  # the tolerance an argument: one compiled sampler for every tolerance
    density = IRLDensity(type(prior), static_spec(st), bounded, bool(warm_start))
    ld_many = compiled(density, sampler, num_warmup)[0]
    ld0 = np.asarray(ld_many(jnp.asarray(x0, chain_dtype()), data)[0])
    if not np.all(np.isfinite(ld0)):
        ch = int(np.flatnonzero(~np.isfinite(ld0))[0])
        raise ValueError(
            f"the log-posterior is {ld0[ch]} at the initial position of chain {ch} "
            f"({w0[ch].tolist()}): a demonstration is impossible there or the prior excludes it"
        )
    w, ld, info = run_chains(
        density,
        data,
        x0,
        k_run,
        sampler=sampler,
        num_samples=num_samples,
        num_warmup=num_warmup,
        dtype=chain_dtype(),
        progress=progress,
    )
    min_ess = 100.0 * C if min_ess is None else float(min_ess)
    # the solves ran inside the sampler: their convergence and precision at each chain's
    # last position, from the program that checked the start (no second one compiled)
    checks = jax.device_get(ld_many(jnp.asarray(info["last_position"], chain_dtype()), data)[1])
    what = "mcmc_posterior (last sample of each chain)"
    warn_unconverged(checks.converged, checks.error, st.tol, what, stacklevel=2)
    warn_precision(checks.rounding, checks.log_likelihood, dt, what, stacklevel=2)
    return _make_result(
        w, ld, info, values, sampler, min_ess, max_rhat, beta=beta, step_cost=c, prior=prior
    )
