"""Marginal entropy and risk-averse selection on hand-made posteriors (§5)."""

import math

import jax.numpy as jnp
import numpy as np
import pytest
import reference as ref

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
    """On the 6 x 6 map of test_posterior and test_posterior_update (their program: the same
    worker compiled it, tests/conftest.py's SAME_PROGRAMS)."""
    phi, pas, rng = ref.random_map(0, 6, 6, 2)
    demos = [ref.random_walk_demo(pas, rng, 5) for _ in range(2)]
    post = rj.discrete_posterior(
        rj.GridMDP(phi, pas, dtype=jnp.float64),
        demos,
        rj.RewardSpace([-1.0, 0.0, 1.0], 2),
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


def test_threshold_tolerates_rounding_of_a_uniform_marginal():
    # a marginal uniform up to float32-solver rounding: 1 - H ~ 1e-11, beyond a 1e-12 slack
    m = np.array([[0.25 + 3e-6, 0.25 - 3e-6, 0.25, 0.25], [0, 0, 0.5, 0.5]])
    h = normalized_entropy(m)
    assert 1e-12 < 1.0 - h[0] < 1e-9
    np.testing.assert_allclose(select_weights(m, W, 0.0), [-2.0, 0.5])
    # but a marginal 1e-3 away from uniform is not "uniform"
    far = np.array([[0.25 + 2e-3, 0.25 - 2e-3, 0.25, 0.25]])
    np.testing.assert_allclose(select_weights(far, W, 0.0), far @ W)


@pytest.fixture(scope="module")
def village_small():
    return rj.load_scenario("village-small")


@pytest.mark.slow  # ~100 CPU-s: one compile per chunk size; test_posterior's sub-batch and
# device tests keep chunking in the default run
def test_chunking_and_device_count_never_change_the_selected_weights(village_small):
    """The same posterior computed in chunks of 1..all weight vectors on 1 or 2 devices
    selects the same risk-averse weights at every epsilon, including epsilon = 0."""
    import jax

    from rabrl_jax.engine.budget import bytes_per_vector

    mdp, demos = village_small.mdp, list(village_small.demos)
    space = rj.RewardSpace([-2.0, -1.0, 0.0, 1.0], mdp.num_features)
    G = len({tuple(d.cells[-1]) for d in demos})
    per = bytes_per_vector(mdp, G)
    eps = [0.0, 0.01, 0.1]
    picks, ents = [], []
    for budget, devices in [(per, 1), (7 * per, 2), (1 << 30, 1)]:
        if devices > len(jax.devices()):
            continue
        post = rj.discrete_posterior(
            mdp,
            demos,
            space,
            beta=1.0,
            prior=rj.priors.modified_uniform(),
            memory_budget=budget,
            devices=devices,
        )
        picks.append(rj.risk_averse_weights(post, eps))
        ents.append(post.entropy())
    assert len(picks) >= 3
    for p in picks[1:]:
        np.testing.assert_array_equal(p, picks[0])
    mud = list(village_small.terrains).index("mud")
    # mud is never driven on: no evidence, so it gets min(W) even at epsilon = 0
    assert picks[0][0, mud] == -2.0
    np.testing.assert_allclose(np.array(ents)[:, mud], 1.0, atol=1e-6)


def test_floor_and_means_bound_the_flagged_weight():
    """A flagged feature gets min(floor, min_j mean_j): never above any feature's mean."""
    m = np.array([[1.0, 0, 0, 0], [0.25] * 4])  # certain in the lowest value, uniform
    mean = np.array([-2.3, -0.5])  # a sample mean below min(W) (MCMC)
    np.testing.assert_allclose(select_weights(m, W, 0.01, mean), [-2.3, -2.3])
    np.testing.assert_allclose(select_weights(m, W, 0.01, mean, floor=-2.5), [-2.3, -2.5])
    np.testing.assert_allclose(select_weights(m, W, 0.01), [-2.0, -2.0])  # exact: min(W)
    batched = select_weights(np.stack([m, m]), W, [0.01], np.array([mean, [-3.0, 0.0]]), -2.5)
    np.testing.assert_allclose(batched, [[[-2.3, -2.5]], [[-3.0, -3.0]]])
    with pytest.raises(ValueError, match="floor"):
        select_weights(m, W, 0.01, floor=np.inf)


def test_risk_averse_weights_of_marginals_points_at_select_weights():
    # was AttributeError: 'numpy.ndarray' object has no attribute 'marginals'
    marg = np.array([[0.5, 0.5], [0.9, 0.1]])
    with pytest.raises(TypeError, match=r"use select_weights\(marginals, values, epsilon\)"):
        rj.risk_averse_weights(marg, 0.01)
    np.testing.assert_allclose(select_weights(marg, [-1.0, 1.0], 0.01), [-1.0, -0.8])
