"""Reward space, priors and the exact discrete posterior (§3-4)."""

import itertools
import math

import jax.numpy as jnp
import numpy as np
import pytest
import reference as ref
from scipy.special import logsumexp, softmax

import rabrl_jax as rj
from rabrl_jax.engine import priors
from rabrl_jax.engine.budget import chunk_size_for


def _problem(seed=0, D=2, H=6, W=6, n_demos=2, dtype=jnp.float64):
    phi, pas, rng = ref.random_map(seed, H, W, D)
    demos = [ref.random_walk_demo(pas, rng, 5) for _ in range(n_demos)]
    return phi, pas, demos, rj.GridMDP(phi, pas, dtype=dtype)


# ---------------------------------------------------------------------------------------------
# reward space and priors


def test_reward_space_order():
    space = rj.RewardSpace([-2, -1, 0, 1], 3)
    assert space.size == 64
    np.testing.assert_array_equal(
        space.weights, np.array(list(itertools.product([-2, -1, 0, 1], repeat=3)), float)
    )
    np.testing.assert_array_equal(space.weights_range(10, 13), space.weights[10:13])
    nonuniform = rj.RewardSpace([-10, -1, 0, 1], 2)
    np.testing.assert_array_equal(nonuniform.weights[4], [-1, -10])


@pytest.mark.parametrize(
    "values,D,match",
    [
        ([], 2, "empty"),
        ([1, 1, 2], 2, "repeated"),
        ([1], 2, "at least 2"),
        ([0, np.nan], 2, "finite"),
        ([0, 1], 0, "num_features"),
    ],
)
def test_reward_space_errors(values, D, match):
    with pytest.raises(ValueError, match=match):
        rj.RewardSpace(values, D)


def test_modified_uniform_zeroes_equal_vectors():
    space = rj.RewardSpace([-1, 0, 1], 2)
    lp = priors.modified_uniform().log_prob(space)
    equal = space.weights[:, 0] == space.weights[:, 1]
    assert np.all(np.isneginf(lp[equal]))
    np.testing.assert_allclose(np.exp(lp[~equal]), 1 / 6)
    np.testing.assert_allclose(np.exp(priors.uniform().log_prob(space)), 1 / 9)


@pytest.mark.parametrize("zero_equal", [True, False])
def test_dirichlet_prior_is_density_at_softmax(zero_equal):
    space = rj.RewardSpace([-2, -1, 0, 1], 3)
    alpha = np.array([1.5, 4.0, 2.0])
    lp = priors.dirichlet(alpha, zero_equal=zero_equal).log_prob(space)
    dens = np.array([np.prod(softmax(w) ** (alpha - 1)) for w in space.weights])
    if zero_equal:
        dens[np.all(space.weights == space.weights[:, :1], axis=1)] = 0
    np.testing.assert_allclose(np.exp(lp), dens / dens.sum(), rtol=1e-12)
    # alpha_1 largest: feature 1 preferred, its prior mean weight is the highest
    p = np.exp(lp)
    assert np.argmax(p @ space.weights) == 1


@pytest.mark.parametrize("alpha,match", [([1.0, 2.0, 3.0], "> 1"), ([[2.0]], "1-D")])
def test_dirichlet_errors(alpha, match):
    with pytest.raises(ValueError, match=match):
        priors.dirichlet(alpha)


def test_dirichlet_wrong_length():
    with pytest.raises(ValueError, match="2 entries but the reward space has 3"):
        priors.dirichlet([2.0, 2.0]).log_prob(rj.RewardSpace([0, 1], 3))


def test_user_log_prior():
    space = rj.RewardSpace([0, 1], 2)
    lp = priors.from_log_prob([0.0, np.log(3), -np.inf, 0.0]).log_prob(space)
    np.testing.assert_allclose(np.exp(lp), [1 / 5, 3 / 5, 0, 1 / 5])
    with pytest.raises(ValueError, match=r"shape \[\|W\|\^D\] = \[4\]"):
        priors.from_log_prob([0.0, 0.0]).log_prob(space)
    with pytest.raises(ValueError, match="every weight vector"):
        priors.from_log_prob([-np.inf] * 4).log_prob(space)


# ---------------------------------------------------------------------------------------------
# posterior


@pytest.mark.parametrize("dtype,rtol", [(jnp.float32, 1e-4), (jnp.float64, 1e-9)])
def test_posterior_matches_reference_loop(dtype, rtol):
    phi, pas, demos, mdp = _problem(dtype=dtype)
    mdp = rj.GridMDP(phi, pas, dtype=dtype)
    space = rj.RewardSpace([-1.0, 0.0, 1.0], 2)
    beta = 0.6
    post = rj.discrete_posterior(
        mdp, demos, space, beta=beta, prior=priors.modified_uniform(), devices=1
    )
    c = post.step_cost
    np.testing.assert_allclose(c, beta * 1.0 + math.log(8) + 0.5)
    ll_ref = ref.log_likelihood_table(phi, pas, space.weights, beta, c, demos).sum(1)
    lp = priors.modified_uniform().log_prob(space)
    joint = ll_ref + lp
    np.testing.assert_allclose(post.log_likelihood, ll_ref, rtol=rtol, atol=rtol)
    fin = np.isfinite(joint)
    np.testing.assert_allclose(
        post.log_prob[fin], (joint - logsumexp(joint))[fin], rtol=rtol, atol=rtol
    )
    assert np.all(np.isneginf(post.log_prob[~fin]))


def test_posterior_properties():
    _, _, demos, mdp = _problem(1, D=3)
    space = rj.RewardSpace([-2, -1, 0, 1], 3)
    post = rj.discrete_posterior(mdp, demos, space, beta=0.3, prior=priors.modified_uniform())
    np.testing.assert_allclose(post.prob.sum(), 1.0, rtol=1e-12)
    m = post.marginals()
    assert m.shape == (3, 4)
    np.testing.assert_allclose(m.sum(-1), 1.0, rtol=1e-12)
    # marginals by explicit summation
    for i in range(3):
        for k, v in enumerate(space.values):
            np.testing.assert_allclose(m[i, k], post.prob[space.weights[:, i] == v].sum())
    h = post.entropy()
    assert h.shape == (3,) and np.all((h >= 0) & (h <= 1))
    np.testing.assert_allclose(post.mean(), post.prob @ space.weights)
    assert post.diagnostics.nonconverged.sum() == 0


def test_permuting_features_permutes_marginals():
    phi, pas, demos, mdp = _problem(2, D=3)
    space = rj.RewardSpace([-2, -1, 0, 1], 3)
    perm = [2, 0, 1]
    kw = dict(beta=0.5, prior=priors.modified_uniform(), step_cost=3.5)
    a = rj.discrete_posterior(mdp, demos, space, **kw)
    b = rj.discrete_posterior(
        rj.GridMDP(phi[..., perm], pas, dtype=jnp.float64), demos, space, **kw
    )
    np.testing.assert_allclose(b.marginals(), a.marginals()[perm], rtol=1e-9, atol=1e-12)


def test_absent_feature_has_the_prior_implied_marginal():
    """Feature 2 is absent from the map: its weight does not change the likelihood, so its
    marginal is what the modified uniform prior implies: P(w_2 = v) is proportional to the sum
    of the likelihoods of (w_0, w_1), except the vector (v, v) which the prior excludes."""
    phi2, pas, demos, _ = _problem(3, D=2)
    phi = np.concatenate([phi2, np.zeros(phi2.shape[:2] + (1,))], axis=-1)
    mdp = rj.GridMDP(phi, pas, dtype=jnp.float64)
    W = [-1.0, 0.0, 1.0]
    post = rj.discrete_posterior(
        mdp,
        demos,
        rj.RewardSpace(W, 3),
        beta=0.5,
        prior=priors.modified_uniform(),
        step_cost=3.0,
    )
    lik = {
        tuple(w): math.exp(sum(ref.demo_log_likelihood(phi2, pas, w, 0.5, 3.0, d) for d in demos))
        for w in itertools.product(W, repeat=2)
    }
    expect = np.array([sum(lik.values()) - lik[(v, v)] for v in W])
    expect /= expect.sum()
    np.testing.assert_allclose(post.marginals()[2], expect, rtol=1e-9)
    assert not np.allclose(expect, 1 / 3)  # not exactly uniform


@pytest.mark.slow  # ~45 CPU-s: batched betas run through the same solve in the sweep tests
def test_beta_array_matches_separate_runs():
    _, _, demos, mdp = _problem(4)
    space = rj.RewardSpace([-1, 0, 1], 2)
    betas = np.array([0.1, 0.5, 1.0])
    kw = dict(prior=priors.modified_uniform(), step_cost=4.0)
    batch = rj.discrete_posterior(mdp, demos, space, beta=betas, **kw)
    assert batch.log_prob.shape == (3, 9)
    assert batch.marginals().shape == (3, 2, 3) and batch.entropy().shape == (3, 2)
    for k, b in enumerate(betas):
        one = rj.discrete_posterior(mdp, demos, space, beta=b, **kw)
        np.testing.assert_allclose(batch.log_prob[k], one.log_prob, rtol=1e-10, atol=1e-12)
    # the default step cost is shared by all betas and uses the largest
    auto = rj.discrete_posterior(mdp, demos, space, beta=betas, prior=priors.uniform())
    np.testing.assert_allclose(auto.step_cost, 1.0 * 1.0 + math.log(8) + 0.5)


def test_chunking_and_devices_do_not_change_the_result():
    _, _, demos, mdp = _problem(5, D=3)
    space = rj.RewardSpace([-2, -1, 0, 1], 3)
    kw = dict(beta=0.4, prior=priors.modified_uniform())
    whole = rj.discrete_posterior(mdp, demos, space, devices=1, **kw)
    per = rj.engine.budget.bytes_per_vector(mdp, 2)
    chunked = rj.discrete_posterior(mdp, demos, space, devices=2, memory_budget=5 * per, **kw)
    np.testing.assert_allclose(chunked.log_prob, whole.log_prob, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(  # each sub-batch size compiles a program of its own (0.8 CPU-s)
    "sub_batch",
    [0, pytest.param(1, marks=pytest.mark.slow), 3],  # 1, 3: the same lax.map path
)
def test_sub_batches_do_not_change_the_likelihoods(sub_batch):
    """A chunk solved in sub-batches (lax.map of vmaps) gives the likelihoods of the
    single vmap (0) and of the float64 reference, and converges everywhere."""
    from rabrl_jax.engine import exact as P
    from rabrl_jax.engine.mdp import demo_arrays

    phi, pas, demos, mdp = _problem(7, D=2, H=7, W=5)
    space = rj.RewardSpace([-1.0, 0.0, 1.0], 2)
    beta, c = 0.6, 0.6 + math.log(8) + 0.5
    arrays = demo_arrays(mdp, [rj.Demonstration(d) for d in demos])
    thetas = beta * space.weights
    ll, conv, iters, _ = P.solve_batch(
        mdp,
        arrays,
        thetas,
        c,
        mdp.static(),
        chunk=9,
        devices=rj.engine.devices.resolve_devices(1),
        sub_batch=sub_batch,
    )
    assert conv.all() and (iters > 0).all()
    ll_ref = ref.log_likelihood_table(phi, pas, space.weights, beta, c, demos)
    np.testing.assert_allclose(ll, ll_ref, rtol=1e-9)


def test_memory_budget_too_small_says_what_fits():
    _, _, demos, mdp = _problem(6)
    with pytest.raises(ValueError, match=r"one weight vector needs .* set memory_budget >= \d+"):
        rj.discrete_posterior(
            mdp,
            demos,
            rj.RewardSpace([0, 1], 2),
            beta=0.3,
            prior=priors.uniform(),
            memory_budget=100,
        )
    assert chunk_size_for(mdp, 1, 1 << 20, 2) % 2 == 0


def test_huge_space_is_refused_before_running():
    mdp = rj.GridMDP(np.zeros((4, 4, 12)))
    with pytest.raises(ValueError, match="weight vectors .* GiB"):
        rj.discrete_posterior(
            mdp,
            [[(0, 0), (1, 1)]],
            rj.RewardSpace(np.arange(8.0), 12),
            beta=0.3,
            prior=priors.uniform(),
        )


def test_impossible_demonstration_is_an_error_with_its_index():
    mdp = rj.GridMDP(np.eye(2)[np.zeros((1, 8), int)], dtype=jnp.float64)
    demos = [[(0, 0), (0, 1)], [(0, 0), (0, 1), (0, 2), (0, 3), (0, 4)]]
    with pytest.raises(ValueError, match="demonstration 1 is impossible under every"):
        rj.discrete_posterior(
            mdp,
            demos,
            rj.RewardSpace([0, 1], 2),
            beta=0.3,
            prior=priors.uniform(),
            step_cost=3.0,
            options=rj.SolverOptions(horizon=2),
        )


def test_posterior_input_errors():
    _, _, demos, mdp = _problem(7)
    space = rj.RewardSpace([-1.0, 0.0, 1.0], 2)  # the shapes of the reference test: no compile
    with pytest.raises(ValueError, match="3 features but the map has 2"):
        rj.discrete_posterior(
            mdp, demos, rj.RewardSpace([0, 1], 3), beta=0.3, prior=priors.uniform()
        )
    with pytest.raises(ValueError, match="beta"):
        rj.discrete_posterior(mdp, demos, space, beta=[0.3, -1.0], prior=priors.uniform())
    # no prior: the modified uniform prior (the same default in every entry point)
    default = rj.discrete_posterior(mdp, demos, space, beta=0.3, devices=1)
    np.testing.assert_array_equal(default.log_prior, priors.modified_uniform().log_prob(space))
    with pytest.raises(TypeError, match="RewardSpace"):
        rj.discrete_posterior(mdp, demos, [0, 1], beta=0.3, prior=priors.uniform())
    with pytest.raises(ValueError, match="no demonstrations"):
        rj.discrete_posterior(mdp, [], space, beta=0.3, prior=priors.uniform())
    with pytest.raises(ValueError, match="every weight vector"):
        rj.discrete_posterior(  # modified uniform over one feature: all vectors all-equal
            rj.GridMDP(np.zeros((3, 3, 1))),
            [[(0, 0), (1, 1)]],
            rj.RewardSpace([0, 1], 1),
            beta=0.3,
            prior=priors.modified_uniform(),
        )


def test_nonconvergence_warns_and_is_recorded():
    _, _, demos, mdp = _problem(8)
    with pytest.warns(RuntimeWarning, match="did not converge"):
        post = rj.discrete_posterior(
            mdp,
            demos,
            rj.RewardSpace([0, 1], 2),
            beta=0.3,
            prior=priors.uniform(),
            options=rj.SolverOptions(max_iters=3),
        )
    assert post.diagnostics.nonconverged.sum() > 0
