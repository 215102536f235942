"""The support of a posterior (engine/support.py): dropped mass, samples, pairs, dispatch."""

import numpy as np
import pytest
from scipy.special import logsumexp

import rabrl_jax as rj
from rabrl_jax.engine.mcmc import MCMCResult
from rabrl_jax.engine.support import Support, as_support


def test_from_log_prob_drops_at_most_the_tolerance():
    space = rj.RewardSpace([-1.0, 0.0, 1.0], 2)
    rng = np.random.default_rng(0)
    lp = rng.normal(size=space.size) * 8
    lp -= logsumexp(lp)

    for tol in (0.0, 1e-9, 1e-3, 0.2):
        s = Support.from_log_prob(lp, space.weights, mass_tol=tol)
        p = np.exp(lp)
        assert s.dropped_mass <= tol + 1e-15
        assert s.dropped_mass == pytest.approx(1.0 - p[s.index].sum(), abs=1e-12)
        assert np.all(np.diff(s.prob) <= 0)  # most probable first
        # nothing more could have been dropped: the next vector would exceed the tolerance
        if s.index.size < space.size:
            assert s.dropped_mass + p[s.index[-1]] > tol


def test_samples_and_pairs_by_hand():
    samples = np.array([[0.0, 1.0], [-1.0, 0.5], [0.0, 1.0], [0.0, 1.0]])
    s = MCMCResult.from_samples(samples).support()
    np.testing.assert_array_equal(s.weights, [[0.0, 1.0], [-1.0, 0.5]])
    np.testing.assert_allclose(s.prob, [0.75, 0.25])
    np.testing.assert_allclose(s.log_prob, np.log([0.75, 0.25]))
    assert s.dropped_mass == 0.0 and s.index is None and s.size == 2 and s.num_features == 2
    # a pair: normalised, zeros dropped, most probable first
    p = as_support((np.array([[1.0], [2.0], [3.0]]), np.array([1.0, 0.0, 3.0])))
    np.testing.assert_array_equal(p.weights, [[3.0], [1.0]])
    np.testing.assert_allclose(p.prob, [0.75, 0.25])
    assert as_support(p) is p


def test_posterior_support_is_the_exact_distribution():
    mdp = rj.GridMDP(np.eye(2)[np.array([[0, 1, 0]])], connectivity=4, dtype=np.float64)
    space = rj.RewardSpace([-1.0, 0.0], 2)
    post = rj.discrete_posterior(
        mdp, [rj.Demonstration([(0, 0), (0, 1), (0, 2)])], space, beta=1.0,
        prior=rj.priors.uniform(),
    )  # fmt: skip
    s = post.support(mass_tol=0.0)
    np.testing.assert_allclose(s.prob, np.exp(post.log_prob)[s.index], rtol=1e-12)
    np.testing.assert_array_equal(s.weights, space.weights[s.index])
    assert as_support(post, mass_tol=0.0).index.tolist() == s.index.tolist()


def test_errors():
    with pytest.raises(ValueError, match="mass_tol"):
        as_support((np.zeros((1, 2)), np.ones(1)), mass_tol=1.0)
    with pytest.raises(ValueError, match="several betas"):
        Support.from_log_prob(np.zeros((2, 3)), np.zeros((3, 1)))
    with pytest.raises(ValueError, match="sum to 0"):
        Support.from_probabilities(np.zeros((2, 1)), np.zeros(2))
    with pytest.raises(ValueError, match=r"\[K, D\]"):
        Support.from_probabilities(np.zeros(2), np.ones(2))
    with pytest.raises(TypeError, match="Support"):
        as_support("posterior")
