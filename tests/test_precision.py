"""The float32 precision warning of the exact posterior (engine/precision.py): measured
against a float64 solve, so it stays silent on ordinary maps and speaks on long paths."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference as ref

import rabrl_jax as rj
from rabrl_jax.engine import precision


def test_an_ordinary_map_gives_no_precision_warning():
    """32x32 random terrain, three simulated demonstrations of 35-63 cells: the solve's bound
    says 1.8e-4 (above the 1e-4 tolerance) while the float32 log-likelihood is within 4e-6 of
    float64's: no warning."""
    phi, pas, _ = ref.random_map(0, 32, 32, 3)
    mdp = rj.GridMDP(phi, np.ones((32, 32), bool), connectivity=4)
    space = rj.RewardSpace([-2, -1, 0, 1], 3)
    c = rj.default_step_cost(mdp, space, 2.0)
    key = jax.random.key(0)
    ends = [((0, 0), (31, 31)), ((31, 0), (0, 31)), ((0, 15), (31, 16))]
    demos = [
        rj.simulate_demonstration(
            mdp, [0.0, -1.0, -2.0], s, g, beta=2.0, step_cost=c, key=jax.random.fold_in(key, i)
        )
        for i, (s, g) in enumerate(ends)
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        post = rj.discrete_posterior(mdp, demos, space, beta=2.0)
    # the bound alone would have warned; the measurement is far below the tolerance
    w = post.map_weights()
    ll64 = precision.float64_log_likelihoods(mdp, demos, 2.0 * w, post.step_cost, None)
    i = int(np.argmax(post.log_prob))
    err = precision.relative_error(post.demo_log_likelihood[i] - ll64, ll64)
    assert err < 1e-5


def test_a_long_corridor_warns_with_the_measured_error():
    """1x2000 in float32: |V| ~ 7000 over 2000 steps leaves no digits."""
    mdp = rj.GridMDP(np.zeros((1, 2000, 1)), dtype=jnp.float32)
    demo = rj.Demonstration([(0, i) for i in range(2000)])
    with pytest.warns(RuntimeWarning, match=r"differs from a float64 solve.*use float64"):
        rj.discrete_posterior(
            mdp,
            [demo],
            rj.RewardSpace([0.0, 1.0], 1),
            beta=1.0,
            prior=rj.priors.uniform(),
            step_cost=3.5,
        )


def test_relative_error_by_hand():
    assert precision.relative_error([0.5, 1e-3], [0.2, -10.0]) == pytest.approx(0.5)
    assert precision.relative_error([np.inf], [1.0]) == 0.0


def test_simulated_demonstration_on_diverging_values_says_so():
    # one-hot grass, w = 0: the values converge only when step_cost > log 8 (= 2.08, the bound
    # of §2); at 0.5 they grow without bound and no draw reaches the goal: the error says why
    mdp = rj.GridMDP(np.ones((6, 6, 1)))
    with pytest.warns(RuntimeWarning, match=r"did not converge.*log \|A\| = 2\.08"):
        with pytest.raises(ValueError, match=r"in 2 tries \(soft value iteration did not conv"):
            rj.simulate_demonstration(
                mdp, [0.0], (0, 0), (5, 5), beta=1.0, step_cost=0.5, key=jax.random.key(0),
                max_tries=2,
            )  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        demo = rj.simulate_demonstration(
            mdp, [0.0], (0, 0), (5, 5), beta=1.0, step_cost=3.0, key=jax.random.key(0)
        )
    assert tuple(demo.cells[-1]) == (5, 5)
