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
