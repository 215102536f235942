"""Marginal entropy and risk-averse selection on hand-made posteriors (SPEC 5)."""

import math

import numpy as np
import pytest

import rabrl_jax as rj
from rabrl_jax.engine.selection import marginals_from_log_prob, normalized_entropy, select_weights

W = np.array([-2.0, -1.0, 0.0, 1.0])


def test_entropy_extremes_and_denominator():
    m = np.array([[1.0, 0, 0, 0], [0.25, 0.25, 0.25, 0.25], [0.5, 0.5, 0, 0]])
    h = normalized_entropy(m)
    np.testing.assert_allclose(h, [0.0, 1.0, 0.5])  # log2|W| = 2 in the denominator


def test_marginals_from_log_prob_by_hand():
    # D = 2, K = 2: P(w) over (0,0), (0,1), (1,0), (1,1)
    p = np.array([0.1, 0.2, 0.3, 0.4])
    m = marginals_from_log_prob(np.log(p), 2, 2)
    np.testing.assert_allclose(m, [[0.3, 0.7], [0.4, 0.6]])


def test_threshold_equality_and_extreme_epsilons():
    # entropy exactly 0.5 for feature 0, 0 for feature 1, 1 for feature 2
    m = np.array([[0, 0, 0.5, 0.5], [0, 0, 0, 1.0], [0.25] * 4])
    # epsilon = 0.5: H >= 1 - 0.5 holds with equality for feature 0 -> lowest value
    np.testing.assert_allclose(select_weights(m, W, 0.5), [-2.0, 1.0, -2.0])
    # just below: the marginal mean 0.5 is kept
    np.testing.assert_allclose(select_weights(m, W, 0.49), [0.5, 1.0, -2.0])
    # epsilon = 0: only the exactly uniform marginal is replaced
    np.testing.assert_allclose(select_weights(m, W, 0.0), [0.5, 1.0, -2.0])
    # epsilon = 1: every feature gets the lowest value
    np.testing.assert_allclose(select_weights(m, W, 1.0), [-2.0, -2.0, -2.0])
    out = select_weights(m, W, [0.0, 0.5, 1.0])
    assert out.shape == (3, 3)
    np.testing.assert_allclose(out[1], [-2.0, 1.0, -2.0])


def test_batched_marginals_give_leading_axes():
    m = np.stack([np.array([[0, 0, 0.5, 0.5], [0.25] * 4])] * 5)  # [B=5, D=2, K=4]
    assert select_weights(m, W, 0.1).shape == (5, 2)
    assert select_weights(m, W, [0.1, 0.2, 0.3]).shape == (5, 3, 2)


@pytest.mark.parametrize("eps", [-0.1, 1.5, np.nan, [[0.1]], []])
def test_epsilon_errors(eps):
    m = np.array([[0.25] * 4])
    with pytest.raises(ValueError, match="epsilon"):
        select_weights(m, W, eps)


def test_marginal_errors():
    with pytest.raises(ValueError, match="sum to 1"):
        normalized_entropy([[0.5, 0.2]])
    with pytest.raises(ValueError, match="non-negative"):
        normalized_entropy([[1.5, -0.5]])
    with pytest.raises(ValueError, match=r"shape \[K\]"):
        select_weights([[0.5, 0.5]], W, 0.1)


def test_risk_averse_weights_of_a_posterior_needs_no_new_solve():
    mdp = rj.GridMDP(np.eye(2)[np.array([[0, 0, 0, 1], [0, 1, 1, 1]])])
    post = rj.discrete_posterior(
        mdp,
        [[(0, 0), (0, 1), (0, 2)]],
        rj.RewardSpace([-1, 0, 1], 2),
        beta=0.5,
        prior=rj.priors.modified_uniform(),
    )
    seconds = post.diagnostics.seconds
    sel = rj.risk_averse_weights(post, [0.0, 0.3, 1.0])
    assert sel.shape == (3, 2)
    np.testing.assert_allclose(sel[2], [-1.0, -1.0])
    np.testing.assert_allclose(sel[0], post.mean())  # nothing exactly uniform
    assert post.diagnostics.seconds == seconds
    h = post.entropy()
    expect = np.where(h >= 0.7, -1.0, post.mean())
    np.testing.assert_allclose(sel[1], expect)
    assert math.isclose(post.risk_averse_weights(1.0)[0], -1.0)


def test_explicit_means_replace_the_marginal_mean_for_certain_features():
    m = np.array([[0, 0, 0.5, 0.5], [0.25] * 4])
    out = select_weights(m, W, 0.1, mean=[0.4, 0.0])
    np.testing.assert_allclose(out, [0.4, -2.0])
    with pytest.raises(ValueError, match="mean must have shape"):
        select_weights(m, W, 0.1, mean=[0.4])
