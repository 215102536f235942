"""Tests of the MCMC posterior (rabrl_jax/engine/mcmc/, §4-5).

The IRL runs share one configuration (map, sampler, warm-up length, sample count) so that the
compiled sampler is reused; the analytic-target tests use a cheap user log-density.
"""

import functools
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rabrl_jax as rj
from rabrl_jax.engine import mcmc
from rabrl_jax.engine.mcmc import BoxPrior, DirichletSoftmaxPrior, GaussianPrior, MCMCResult

BETA = 1.0
STEP_COST = 16.5  # keeps the whole grid [-3.5, 7]^2 inside the convergent region (§2)
NUM_CHAINS, NUM_SAMPLES, NUM_WARMUP = 4, 500, 300


def _map():
    rng = np.random.default_rng(3)
    H = W = 6
    feats = rng.uniform(0.0, 1.0, (H, W, 2))
    feats[:, 3, 0] = 1.0  # a column rich in feature 0 that the demonstrations follow
    mdp = rj.GridMDP(feats, connectivity=8, dtype=jnp.float32)
    demos = [
        rj.Demonstration([(0, 2), (0, 3), (1, 3), (2, 3), (3, 3), (4, 3), (5, 3)]),
        rj.Demonstration([(5, 4), (4, 3), (3, 3), (2, 3), (1, 3), (0, 4)]),
        rj.Demonstration([(2, 0), (2, 1), (3, 2), (3, 3), (2, 4), (2, 5)]),
    ]
    return mdp, demos


@pytest.fixture(scope="module")
def problem():
    return _map()


def _run(problem, key=0, **kw):
    mdp, demos = problem
    args = dict(
        beta=BETA,
        prior=GaussianPrior(0.0, 1.0),
        step_cost=STEP_COST,
        num_chains=NUM_CHAINS,
        num_samples=NUM_SAMPLES,
        num_warmup=NUM_WARMUP,
        key=jax.random.key(key),
    )
    args.update(kw)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return rj.mcmc.mcmc_posterior(mdp, demos, **args)


@pytest.fixture(scope="module")
def nuts_result(problem):
    return _run(problem)


def _grid_moments(problem):
    """Marginal means and sds of the exact posterior on a fine 85 x 85 grid (spacing 0.125) with
    the same prior; the grid spans more than 4.5 posterior sds on each side of the mean."""
    mdp, demos = problem
    values = np.linspace(-3.5, 7.0, 85)
    space = rj.RewardSpace(values, 2)
    w = space.weights
    log_prior = np.sum(-0.5 * w**2, axis=1)
    post = rj.discrete_posterior(
        mdp,
        demos,
        space,
        beta=BETA,
        prior=rj.priors.from_log_prob(log_prior),
        step_cost=STEP_COST,
    )
    m = post.marginals()  # [2, 85]
    mean = m @ values
    sd = np.sqrt(m @ values**2 - mean**2)
    return mean, sd


# ~190 CPU-s with the two below (a NUTS run on the grid problem and its exact 85x85
# reference); the default run checks NUTS against an analytic Gaussian
@pytest.mark.slow
def test_nuts_matches_exact_grid_posterior(problem, nuts_result):
    res = nuts_result
    mean_g, sd_g = _grid_moments(problem)
    ess = res.diagnostics.ess_bulk
    assert res.samples.shape == (NUM_CHAINS, NUM_SAMPLES, 2)
    assert np.all(res.diagnostics.rhat < 1.02), res.summary()
    assert np.all(ess > 300), res.summary()
    # the likelihood must matter, else this compares two priors
    assert abs(mean_g[0]) > 0.2 or abs(mean_g[1]) > 0.2
    mean, sd = res.mean(), res.std()
    # Monte Carlo tolerances from the reported bulk ESS (5 standard errors) plus a small
    # allowance for the grid's discretisation
    tol_mean = 5.0 * sd_g / np.sqrt(ess) + 0.01
    tol_sd = 5.0 * sd_g / np.sqrt(2.0 * ess) + 0.01
    assert np.all(np.abs(mean - mean_g) < tol_mean), (mean, mean_g, tol_mean)
    assert np.all(np.abs(sd - sd_g) < tol_sd), (sd, sd_g, tol_sd)
    assert np.all(res.mcse_mean() > 0)


@pytest.mark.slow  # shares the NUTS run above
def test_same_key_same_samples(problem, nuts_result):
    again = _run(problem)
    np.testing.assert_array_equal(again.samples, nuts_result.samples)
    other = _run(problem, key=1)
    assert not np.array_equal(other.samples, nuts_result.samples)


@pytest.mark.slow  # shares the NUTS run above
def test_result_api(nuts_result):
    res = nuts_result
    m = res.marginals()
    assert m.shape == (2, 4)
    np.testing.assert_allclose(m.sum(-1), 1.0)
    np.testing.assert_array_equal(res.values, mcmc.DEFAULT_BIN_VALUES)
    h = res.entropy()
    assert h.shape == (2,) and np.all((h >= 0) & (h <= 1))
    ci = res.credible_interval(0.9)
    assert ci.shape == (2, 2) and np.all(ci[:, 0] < res.mean()) and np.all(res.mean() < ci[:, 1])
    # the generic selection API and the method agree: the sample mean for certain features
    np.testing.assert_allclose(rj.risk_averse_weights(res, 0.0), res.mean())
    np.testing.assert_allclose(res.risk_averse_weights(0.0), res.mean())
    low = min(-2.5, res.mean().min())  # the lowest bin edge, or a lower mean
    np.testing.assert_allclose(res.risk_averse_weights(1.0), [low, low])
    assert res.risk_averse_weights([0.0, 1.0]).shape == (2, 2)
    text = res.summary(feature_names=["grass", "gravel"])
    assert "nuts" in text and "grass" in text and "R-hat" in text and "ESS" in text
    d = res.diagnostics
    assert d.divergences.shape == (NUM_CHAINS,) and d.acceptance_rate.shape == (NUM_CHAINS,)
    assert np.all(d.acceptance_rate > 0.5)
    assert d.sampling_seconds > 0 and np.all(d.grad_evals >= NUM_SAMPLES)


@functools.cache
def _gaussian_target():
    mean = jnp.array([1.0, -0.5])
    sd = jnp.array([0.5, 1.5])
    corr = 0.5
    cov = jnp.array(
        [[sd[0] ** 2, corr * sd[0] * sd[1]], [corr * sd[0] * sd[1], sd[1] ** 2]], jnp.float32
    )
    prec = jnp.linalg.inv(cov)

    def logdensity(w):
        d = w - mean.astype(w.dtype)
        return -0.5 * d @ prec.astype(w.dtype) @ d

    return logdensity, np.asarray(mean), np.asarray(sd)


_INIT = np.array([[0.0, 0.0], [2.0, -2.0], [-1.0, 1.0], [1.0, 1.0]])


@pytest.mark.parametrize("sampler", ["nuts", "mala", "rwm"])
def test_sampler_on_analytic_gaussian(sampler):
    logdensity, mean, sd = _gaussian_target()
    init = _INIT
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = mcmc.sample_log_density(
            logdensity,
            init,
            key=jax.random.key(7),
            sampler=sampler,
            num_samples=2000,
            num_warmup=500,
            dtype=jnp.float32,
        )
    ess = res.diagnostics.ess_bulk
    assert np.all(res.diagnostics.rhat < 1.02), res.summary()
    assert np.all(ess > 200), res.summary()
    tol_mean = 5.0 * sd / np.sqrt(ess)
    tol_sd = 5.0 * sd / np.sqrt(2.0 * ess)
    assert np.all(np.abs(res.mean() - mean) < tol_mean), (res.mean(), tol_mean)
    assert np.all(np.abs(res.std() - sd) < tol_sd), (res.std(), tol_sd)
    # the sample correlation too
    x = res.flat_samples
    assert abs(np.corrcoef(x.T)[0, 1] - 0.5) < 0.1


def test_mala_short_warmup_keeps_finite_scales():
    """Warm-ups of 20-34 steps have metric windows of one sample (no variance): the scale is
    kept there instead of becoming NaN."""
    # under jit: one program per length (op by op, each small step compiles one of its own)
    warmup = jax.jit(mcmc.mala.warmup, static_argnums=(0, 3))
    for n in (20, 34):
        _, params = warmup(_gaussian_target()[0], jax.random.key(0), jnp.zeros(2), n)
        assert np.all(np.isfinite(np.asarray(params["scale"]))), n
        assert np.isfinite(float(params["step_size"])), n


def test_progress_bar_gives_the_same_samples(capsys):
    """Sampling in chunks for the progress bar does not change the samples (same key). Same
    configuration as the MALA Gaussian test, so only the chunked loop is compiled anew."""
    logdensity = _gaussian_target()[0]
    kw = dict(key=jax.random.key(7), sampler="mala", num_samples=2000, num_warmup=500)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        a = mcmc.sample_log_density(logdensity, _INIT, progress=True, **kw)
        b = mcmc.sample_log_density(logdensity, _INIT, progress=False, **kw)
    np.testing.assert_array_equal(a.samples, b.samples)
    assert "mcmc" in capsys.readouterr().err


def test_histogram_entropy_equals_discrete_entropy_on_grid():
    rng = np.random.default_rng(0)
    values = np.array([-2.0, -1.0, 0.0, 1.0])
    space = rj.RewardSpace(values, 2)
    p = rng.dirichlet(np.ones(space.size))
    n = 40_000
    counts = rng.multinomial(n, p)
    samples = np.repeat(space.weights, counts, axis=0)
    rng.shuffle(samples)
    res = MCMCResult.from_samples(samples.reshape(4, n // 4, 2), bins=values)
    # the discrete entropy of the exact distribution the samples represent
    q = counts / n
    marg = rj.engine.selection.marginals_from_log_prob(np.log(np.maximum(q, 1e-300)), 4, 2)
    np.testing.assert_allclose(res.marginals(), marg, atol=1e-12)
    np.testing.assert_allclose(res.entropy(), rj.normalized_entropy(marg), atol=1e-12)
    # and it is close to the entropy of p itself
    marg_p = rj.engine.selection.marginals_from_log_prob(np.log(p), 4, 2)
    np.testing.assert_allclose(res.entropy(), rj.normalized_entropy(marg_p), atol=1e-2)


def test_histogram_bins_open_ends_and_edges():
    s = np.array([[-9.0, 0.0], [-1.5, 0.49], [0.5, 0.51], [7.0, 2.0]])
    res = MCMCResult.from_samples(s[None], bins=[-1.0, 0.0, 1.0])
    # edges at -0.5 and 0.5; a sample on an edge counts in the upper bin
    np.testing.assert_allclose(res.marginals(), [[0.5, 0.0, 0.5], [0.0, 0.5, 0.5]])
    with pytest.raises(ValueError, match="increasing"):
        MCMCResult.from_samples(s[None], bins=[1.0, 0.0])
    with pytest.raises(ValueError, match="at least 2"):
        MCMCResult.from_samples(s[None], bins=[1.0])


def test_warnings_are_loud():
    rng = np.random.default_rng(1)
    # two chains stuck in different places: R-hat is large
    x = np.concatenate([rng.normal(0, 1, (1, 100, 1)), rng.normal(5, 1, (1, 100, 1))])
    res = MCMCResult.from_samples(x)
    assert not res.ok
    assert any("R-hat" in w for w in res.warnings)
    assert any("ESS" in w for w in res.warnings)
    assert "WARNING" in res.summary()


def test_priors_log_prob():
    # each log-density under jit, as the samplers call it (op by op: a program per operation)
    w = np.array([[0.3, -0.2], [1.0, 2.0]])
    g = GaussianPrior([0.0, 1.0], [1.0, 2.0])
    expect = (
        -0.5 * ((w[:, 0]) ** 2 + ((w[:, 1] - 1.0) / 2.0) ** 2) - np.log(2.0) - np.log(2 * np.pi)
    )
    np.testing.assert_allclose(jax.jit(g.log_prob)(w), expect, rtol=1e-6)
    b = BoxPrior(-1.0, 1.5)
    lp = np.asarray(jax.jit(b.log_prob)(w))
    np.testing.assert_allclose(lp[0], -2 * np.log(2.5), rtol=1e-6)
    assert lp[1] == -np.inf
    d = DirichletSoftmaxPrior([2.0, 3.0])
    # invariant to shifts up to the Gaussian on the mean weight
    a0, a1 = np.asarray(jax.jit(d.log_prob)(np.array([[0.0, 1.0], [1.0, 2.0]])))
    np.testing.assert_allclose(a0 + 0.5 * 0.5**2, a1 + 0.5 * 1.5**2, rtol=1e-6)
    assert mcmc.default_prior() == BoxPrior(-2.5, 1.5)
    assert mcmc.default_prior([0.0, 1.0, 3.0]) == BoxPrior(-0.5, 4.0)
    with pytest.raises(ValueError, match="low < high"):
        BoxPrior(1.0, 0.0)
    with pytest.raises(ValueError, match="scale"):
        GaussianPrior(0.0, -1.0)
    with pytest.raises(ValueError, match="alpha"):
        DirichletSoftmaxPrior([0.0, 1.0])


def test_bad_inputs(problem):
    mdp, demos = problem
    base = dict(beta=BETA, step_cost=STEP_COST, key=jax.random.key(0), num_samples=10)
    with pytest.raises(ValueError, match="num_chains"):
        mcmc.mcmc_posterior(mdp, demos, num_chains=0, **base)
    with pytest.raises(ValueError, match="sampler"):
        mcmc.mcmc_posterior(mdp, demos, sampler="hmc", **base)
    with pytest.raises(ValueError, match="not finite"):
        mcmc.mcmc_posterior(mdp, demos, initial_position=[np.nan, 0.0], **base)
    with pytest.raises(ValueError, match="support"):
        mcmc.mcmc_posterior(
            mdp, demos, prior=BoxPrior(-1.0, 1.0), initial_position=[0.0, 2.0], **base
        )
    with pytest.raises(ValueError, match="shape"):
        mcmc.mcmc_posterior(mdp, demos, initial_position=[0.0, 0.0, 0.0], **base)
    with pytest.raises(ValueError, match="convergent region"):
        mcmc.mcmc_posterior(
            mdp, demos, prior=GaussianPrior(0.0, 1.0), initial_position=[20.0, 20.0], **base
        )
    with pytest.raises(ValueError, match="too small"):
        mcmc.mcmc_posterior(mdp, demos, **{**base, "step_cost": 1.0})
    with pytest.raises(ValueError, match="key"):
        mcmc.mcmc_posterior(mdp, demos, **{**base, "key": None})
    with pytest.raises(TypeError, match="continuous prior"):
        mcmc.mcmc_posterior(mdp, demos, prior=rj.priors.modified_uniform(), **base)
    with pytest.raises(ValueError, match="D = 2"):
        mcmc.mcmc_posterior(mdp, demos, prior=GaussianPrior([0.0, 0.0, 0.0], 1.0), **base)
    with pytest.raises(ValueError, match="num_samples"):
        mcmc.mcmc_posterior(mdp, demos, **{**base, "num_samples": 0})
    with pytest.raises(ValueError, match="beta"):
        mcmc.mcmc_posterior(mdp, demos, **{**base, "beta": -1.0})
    logdensity = _gaussian_target()[0]
    with pytest.raises(ValueError, match="not finite"):
        mcmc.sample_log_density(logdensity, [[np.inf, 0.0]], key=jax.random.key(0))
    with pytest.raises(ValueError, match="num_chains"):
        mcmc.sample_log_density(logdensity, np.zeros((0, 2)), key=jax.random.key(0))
    with pytest.raises(ValueError, match="log-density"):
        mcmc.sample_log_density(
            lambda w: jnp.where(w[0] > 0, 0.0, -jnp.inf), [[-1.0, 0.0]], key=jax.random.key(0)
        )


def test_initial_position_on_box_boundary(problem):
    """The box is open: a start on its boundary is outside the support."""
    mdp, demos = problem
    with pytest.raises(ValueError, match="support"):
        mcmc.mcmc_posterior(
            mdp,
            demos,
            beta=BETA,
            prior=BoxPrior(-1.0, 1.0),
            step_cost=STEP_COST,
            key=jax.random.key(0),
            initial_position=[[0.0, 0.0], [1.0, 0.0]],
            num_chains=2,
        )


@pytest.mark.slow
@pytest.mark.parametrize("sampler", ["mala", "rwm"])
def test_other_samplers_match_grid_posterior(problem, sampler):
    res = _run(problem, sampler=sampler, num_samples=2000)
    mean_g, sd_g = _grid_moments(problem)
    ess = res.diagnostics.ess_bulk
    assert np.all(res.diagnostics.rhat < 1.02), res.summary()
    assert np.all(np.abs(res.mean() - mean_g) < 5.0 * sd_g / np.sqrt(ess) + 0.01)
    assert np.all(np.abs(res.std() - sd_g) < 5.0 * sd_g / np.sqrt(2.0 * ess) + 0.01)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["box", "dirichlet"])
def test_other_priors_run(problem, name):
    prior = {  # built here, not at collection: a prior's constructor runs JAX operations
        "box": lambda: BoxPrior(-3.0, 2.0),
        "dirichlet": lambda: DirichletSoftmaxPrior([2.0, 3.0], shift_scale=1.0),
    }[name]()
    res = _run(problem, prior=prior, num_samples=200, num_warmup=200)
    assert np.all(np.isfinite(res.samples))
    if isinstance(prior, BoxPrior):
        assert np.all((res.samples > -3.0) & (res.samples < 2.0))


def test_default_prior_is_the_box_of_the_bins(problem):
    """prior=None is uniform on the union of the bins (checked before anything compiles: a
    start outside the box is refused naming the prior), and the histogram of such a prior, what
    a feature without evidence keeps, is flagged; GaussianPrior(0, 1), the old default, is not
    (its exact histogram on W has entropy 0.904)."""
    from scipy.stats import norm

    mdp, demos = problem
    base = dict(beta=BETA, step_cost=STEP_COST, key=jax.random.key(0), num_samples=10)
    with pytest.raises(ValueError, match=r"support of the prior BoxPrior\(low=\(-2.5,\)"):
        mcmc.mcmc_posterior(mdp, demos, initial_position=[0.0, 1.6], **base)
    with pytest.raises(ValueError, match=r"BoxPrior\(low=\(-0.5,\), high=\(4.0,\)\)"):
        mcmc.mcmc_posterior(mdp, demos, bins=[0.0, 1.0, 3.0], initial_position=[0.0, 4.5], **base)
    x = np.random.default_rng(0).uniform(-2.5, 1.5, (4000, 1))  # the shape of the test below
    res = MCMCResult.from_samples(x[None])
    assert res.entropy()[0] >= 0.99 and res.risk_averse_weights(0.01)[0] == -2.5
    edges = np.array([-np.inf, -1.5, -0.5, 0.5, np.inf])
    h = rj.normalized_entropy(np.diff(norm.cdf(edges))[None])[0]
    assert h == pytest.approx(0.904, abs=1e-3) and h < 0.99


def test_flagged_feature_never_cheaper_than_a_certain_one():
    """QA: a certain feature whose samples sit in the lowest bin has a sample mean below the
    lowest bin centre (-2.3 < -2); the flagged feature must get no more than that, i.e. the
    lowest bin edge -2.5 (the box prior's lower bound), or a certain mean below even that."""
    rng = np.random.default_rng(0)
    certain = rng.uniform(-2.45, -2.15, 4000)  # all in the bin centred on -2: entropy 0
    unseen = rng.uniform(-2.5, 1.5, 4000)  # the box prior: entropy ~1
    res = MCMCResult.from_samples(np.stack([certain, unseen], -1)[None])
    assert res.entropy()[0] == 0.0 and res.entropy()[1] > 0.99
    assert res.risk_floor() == -2.5
    w = res.risk_averse_weights(0.01)
    assert w[0] == pytest.approx(certain.mean()) and w[0] < -2.0
    assert w[1] == -2.5 and w[1] <= w[0]
    np.testing.assert_array_equal(rj.risk_averse_weights(res, 0.01), w)
    # a certain mean below the lowest edge (possible under a Gaussian prior) lowers it further
    deep = MCMCResult.from_samples(np.stack([certain - 1.0, unseen], -1)[None])
    w = deep.risk_averse_weights(0.01)
    assert w[1] == pytest.approx((certain - 1.0).mean()) and w[1] == w[0]
    # uneven bins: the edge is half the first gap below the first centre
    other = MCMCResult.from_samples(unseen[:, None], bins=[0.0, 1.0, 3.0])
    assert other.risk_floor() == -0.5


@pytest.mark.slow
def test_default_prior_keeps_an_unseen_feature_flagged(problem):
    """End to end: a feature with no evidence (zero everywhere) keeps the default box prior,
    its histogram is uniform and risk-averse selection gives it the lowest bin edge (§5)."""
    mdp, demos = problem
    feats = mdp.features_np.copy()
    feats[..., 1] = 0.0
    unseen = rj.GridMDP(feats, connectivity=8, dtype=jnp.float32)
    res = _run((unseen, demos), prior=None)
    assert res.prior == BoxPrior(-2.5, 1.5)
    assert res.entropy()[1] >= 0.99
    assert res.risk_averse_weights(0.01)[1] == min(-2.5, res.mean().min())
