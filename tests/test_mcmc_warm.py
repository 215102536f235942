"""MCMC warm starts (rabrl_jax/engine/mcmc/{mala,rwm,chains}.py, §11.4): the kernels that carry
the soft values are blackjax's transitions, the warm-started log-density and gradient equal the
cold ones, a warm chain gives the cold chain's samples for the same key, with fewer sweeps; the
program that checks the chains' start and end gives a plain solve's diagnostics."""

import functools
import warnings

import blackjax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference as ref

import rabrl_jax as rj
from rabrl_jax.engine import mdp as M
from rabrl_jax.engine.mcmc import GaussianPrior, mala, rwm
from rabrl_jax.engine.mcmc.density import IRLData, IRLDensity

STEP_COST = 4.0


@pytest.fixture(scope="module")
def problem():
    """A 12 x 14 map with obstacles (paths of ~20 moves) and two demonstrations, float64."""
    phi, pas, rng = ref.random_map(5, 12, 14, 2)
    cells = ref.random_walk_demo(pas, rng, 25)
    mdp = rj.GridMDP(phi, pas, dtype=jnp.float64)
    return mdp, [cells, cells[4:]]


def _density(mdp, demos):
    prior = GaussianPrior(0.0, 1.0)
    a, b = prior.params(mdp.num_features)
    phi = mdp.features_np[mdp.passable_np]
    bound = STEP_COST - np.log(mdp.num_actions) - 0.05
    data = IRLData(
        M.demo_arrays(mdp, demos),
        mdp.dynamics,
        *(jnp.asarray(v, jnp.float64) for v in (1.0, STEP_COST, a, b, phi, bound)),
    )
    return IRLDensity(type(prior), mdp.static(), True, True), data


@pytest.mark.slow  # ~160 CPU-s of compiling; the default run keeps the kernel and sweep tests
def test_warm_log_density_and_gradient_equal_cold(problem):
    density, data = _density(*problem)

    @jax.jit
    def both(z, init):
        (ld, values), g = jax.value_and_grad(
            lambda zz: density.evaluate(data, zz, init), has_aux=True
        )(z)
        return ld, g, values

    rng = np.random.default_rng(0)
    for _ in range(4):
        z0 = jnp.asarray(rng.normal(0.0, 0.7, 2))
        z1 = z0 + jnp.asarray(rng.normal(0.0, 0.05, 2))
        _, _, v0 = both(z0, None)
        ld_c, g_c, v_c = both(z1, None)
        ld_w, g_w, v_w = both(z1, v0)
        np.testing.assert_allclose(float(ld_w), float(ld_c), rtol=1e-11)
        np.testing.assert_allclose(np.asarray(g_w), np.asarray(g_c), rtol=1e-8, atol=1e-10)
        fin = np.asarray(v_c) > M.REACH
        np.testing.assert_allclose(np.asarray(v_w)[fin], np.asarray(v_c)[fin], rtol=1e-10)
        # __call__ (the cold path and blackjax's warm-up) is the same log-density
        np.testing.assert_allclose(float(density(data, z1)), float(ld_c), rtol=1e-14)


def _gauss(z):
    return -0.5 * jnp.sum((z - jnp.asarray([0.3, -0.2])) ** 2 / jnp.asarray([1.0, 0.25]))


def test_warm_kernels_are_blackjax_transitions():
    """With a log-density that ignores the carried values, the warm kernels make exactly
    blackjax's transitions (same keys, same arithmetic): bit-identical chains."""

    def evaluate(z, values):
        return _gauss(z), values + 1.0  # values count the proposals

    keys = jax.random.split(jax.random.key(3), 30)
    z0 = jnp.asarray([1.0, 1.0])
    cases = (
        (mala, blackjax.mala.init(z0, _gauss), {"step_size": 0.3, "scale": jnp.array([1.0, 0.5])}),
        (rwm, blackjax.additive_step_random_walk.init(z0, _gauss), {"step_size": jnp.ones(2)}),
    )
    for mod, st0, params in cases:
        cold = jax.lax.scan(lambda s, k: mod.step(_gauss, k, s, params)[::2], st0, keys)[1]
        warm_st = mod.warm_init(st0, jnp.zeros(()))
        last, warm = jax.lax.scan(
            lambda s, k: mod.warm_step(evaluate, k, s, params)[::2], warm_st, keys
        )
        np.testing.assert_array_equal(np.asarray(warm[0]), np.asarray(cold[0]))  # acceptance
        assert 0.2 < float(jnp.mean(cold[0])) < 1.0
        assert float(last.values) > 0  # the accepted proposals' values were kept


def _run(mdp, demos, sampler, warm, num_samples=25):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # too few samples for ESS / R-hat
        return rj.mcmc_posterior(
            mdp,
            demos,
            beta=1.0,
            prior=GaussianPrior(0.0, 1.0),
            step_cost=STEP_COST,
            num_chains=2,
            num_samples=num_samples,
            num_warmup=20,
            key=jax.random.key(1),
            sampler=sampler,
            warm_start=warm,
        )


@pytest.mark.slow  # ~300 CPU-s: two whole chains; warm starts are off by default
@pytest.mark.parametrize("sampler", ["mala", "rwm"])
def test_warm_chain_gives_the_cold_samples(problem, sampler):
    mdp, demos = problem
    cold = _run(mdp, demos, sampler, False)
    warm = _run(mdp, demos, sampler, True)
    np.testing.assert_array_equal(
        warm.diagnostics.acceptance_rate > 0, cold.diagnostics.acceptance_rate > 0
    )
    # same accept/reject decisions: the positions agree to the solver's tolerance
    np.testing.assert_allclose(warm.samples, cold.samples, rtol=0, atol=1e-9)
    np.testing.assert_allclose(warm.log_density, cold.log_density, rtol=1e-10)
    moved = np.any(np.diff(cold.samples, axis=1) != 0, axis=-1).mean()
    assert 0.1 < moved < 1.0, moved


# ~190 CPU-s of compiling; the default run checks the warm kernels' transitions
@pytest.mark.slow
def test_warm_starts_along_a_chain_take_fewer_sweeps(problem):
    """Each sample solved from the values of the chain's previous sample (what the warm
    kernels do for an accepted move) takes fewer sweeps than a cold solve, same values."""
    mdp, demos = problem
    w = _run(mdp, demos, "mala", False).samples[0]
    arrays, st, dyn = M.demo_arrays(mdp, demos), mdp.static(), mdp.dynamics

    @functools.partial(jax.jit, static_argnums=2)
    def solve(wv, init, cold):
        r = M.reward_map(dyn.features, wv, STEP_COST)
        return M.demo_log_likelihood_plain(r, arrays, dyn, st, None if cold else init)

    prev = solve(jnp.asarray(w[0]), None, True)
    sweeps_cold = sweeps_warm = 0
    for i in range(1, w.shape[0]):
        cold = solve(jnp.asarray(w[i]), None, True)
        warm = solve(jnp.asarray(w[i]), prev.values, False)
        assert bool(np.all(warm.converged))
        np.testing.assert_allclose(warm.log_likelihood, cold.log_likelihood, rtol=1e-11)
        sweeps_cold += int(np.sum(cold.num_iters))
        sweeps_warm += int(np.sum(warm.num_iters))
        prev = warm
    assert sweeps_warm < sweeps_cold, (sweeps_warm, sweeps_cold)


def test_start_check_program_gives_the_solves_diagnostics(problem):
    """The chain-vmapped log-density of ``chains.compiled`` (which checks the chains' start and,
    in the same program, their last positions) returns the log-density and the diagnostics
    of a plain solve at each position, with the tolerance an argument (as mcmc_posterior
    passes it) giving the numbers of the solve that has it as a static number."""
    import dataclasses

    from rabrl_jax.engine.mcmc.chains import compiled
    from rabrl_jax.engine.mdp.spec import static_spec, tol_argument

    mdp, demos = problem
    density, data = _density(mdp, demos)
    st, dyn, arrays = mdp.static(), mdp.dynamics, data.arrays
    density = dataclasses.replace(density, st=static_spec(st))
    data = data._replace(tol=M.device_array(tol_argument(st, jnp.float64)))
    z = jnp.asarray([[0.3, -0.4], [-0.8, 0.1]])
    ld, checks = compiled(density, "rwm", 0)[0](z, data)

    @jax.jit
    def plain(zz):
        r = M.reward_map(dyn.features, zz, STEP_COST)
        return M.demo_log_likelihood_plain(r, arrays, dyn, st)

    for c in range(2):
        want = plain(z[c])
        log_prior = -0.5 * float(jnp.sum(z[c] ** 2)) - np.log(2 * np.pi)
        np.testing.assert_allclose(float(ld[c]), float(want.log_likelihood.sum()) + log_prior)
        np.testing.assert_array_equal(checks.converged[c], want.converged)
        np.testing.assert_array_equal(checks.num_iters[c], want.num_iters)
        np.testing.assert_array_equal(checks.error[c], want.error)
        np.testing.assert_array_equal(checks.rounding[c], want.rounding)
        # two programs (chain-vmapped density, one plain solve): XLA may fuse the final sums
        # differently and round them apart by an ulp (seen at XLA's default level, CI's run)
        np.testing.assert_allclose(checks.log_likelihood[c], want.log_likelihood, rtol=1e-13)


@pytest.mark.slow  # a whole chain on a 400-cell corridor
def test_last_samples_are_checked():
    """float32 on a long corridor cannot hold the log-likelihood's digits: mcmc_posterior says
    so for the chains' last samples (from the program that checked their start)."""
    mdp = rj.GridMDP(np.zeros((1, 400, 1)), dtype=jnp.float32)
    demo = rj.Demonstration([(0, i) for i in range(400)])
    kw = dict(beta=1.0, step_cost=3.5, num_chains=2, num_samples=5, num_warmup=0)
    with pytest.warns(RuntimeWarning, match=r"last sample of each chain.*use float64"):
        rj.mcmc_posterior(mdp, demo, key=jax.random.key(0), sampler="rwm", **kw)
    # another tolerance is an argument of the same compiled sampler
    from compiles import count_compiles

    with count_compiles() as n, pytest.warns(RuntimeWarning, match="use float64"):
        rj.mcmc_posterior(
            mdp,
            demo,
            key=jax.random.key(0),
            sampler="rwm",
            options=rj.SolverOptions(tol=1e-4),
            **kw,
        )
    assert n[0] == 0
