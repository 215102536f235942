"""Discrete priors: what a wrong prior argument is told."""

import numpy as np
import pytest

from rabrl_jax.engine import priors


@pytest.mark.parametrize("name", ["uniform", "modified-uniform"])
def test_a_prior_name_is_told_to_use_the_object(name):
    with pytest.raises(
        ValueError, match=r"a prior is an object, not its name.*priors\.uniform\(\)"
    ):
        priors.resolve(name)


def test_objects_and_arrays_still_resolve():
    assert isinstance(priors.resolve(priors.uniform()), priors.Prior)
    assert isinstance(priors.resolve(np.zeros(4)), priors.Prior)


def test_a_prior_function_not_called_is_told_to_call_it():
    # prior=rabrl_jax.priors.uniform raised float()'s "not 'function'"
    with pytest.raises(ValueError, match=r"made by calling its function.*priors\.uniform\(\)"):
        priors.resolve(priors.uniform)


def test_probabilities_given_as_a_log_prior_are_refused():
    # [0.9, 0.1, 0, 0] read as logs is the prior [0.44, 0.20, 0.18, 0.18], silently
    from rabrl_jax import RewardSpace

    space = RewardSpace([0.0, 1.0], 2)
    with pytest.raises(ValueError, match=r"looks like probabilities.*np\.log\(p\)"):
        priors.resolve(np.array([0.9, 0.1, 0.0, 0.0])).log_prob(space)
    p = np.array([0.4, 0.3, 0.2, 0.1])
    np.testing.assert_allclose(np.exp(priors.resolve(np.log(p)).log_prob(space)), p)
    flat = priors.resolve(np.full(4, 0.25)).log_prob(space)  # constant: uniform either way
    logs = np.array([1.0, 0.0, 0.0, 0.0])  # meant as logs: the message's shift passes them
    with pytest.raises(ValueError, match="shifted by a constant"):
        priors.resolve(logs).log_prob(space)
    np.testing.assert_allclose(
        priors.resolve(logs - 1.0).log_prob(space), logs - np.log(np.exp(logs).sum())
    )
    np.testing.assert_allclose(np.exp(flat), 0.25)


def test_the_modified_uniform_prior_of_one_feature_names_the_uniform_prior():
    # was "the modified uniform prior gives probability 0 to every weight vector", no way out
    from rabrl_jax import RewardSpace

    with pytest.raises(ValueError, match=r"of one feature.*priors\.uniform\(\) for D = 1"):
        priors.modified_uniform().log_prob(RewardSpace([-1.0, 0.0], 1))
    assert np.isfinite(priors.modified_uniform().log_prob(RewardSpace([-1.0, 0.0], 2))).sum() == 2
