"""The reward space W^D and the default step cost (§2)."""

import math

import numpy as np
import pytest

import rabrl_jax as rj


def test_default_step_cost_checks_beta_and_margin():
    """A negative or NaN beta gave a step cost (a negative beta a smaller one), silently."""
    mdp = rj.GridMDP(np.eye(2)[np.zeros((3, 4), int)])
    space = rj.RewardSpace([-1, 0, 1], num_features=2)
    c = rj.default_step_cost(mdp, space, 0.3)
    assert c == pytest.approx(0.3 * 1 + math.log(mdp.num_actions) + 0.5)
    assert rj.default_step_cost(mdp, space, [0.1, 0.3]) == c  # the largest beta
    for beta in (-1.0, math.nan, [0.3, -0.1], []):
        with pytest.raises(ValueError, match="beta"):
            rj.default_step_cost(mdp, space, beta)
    for margin in (0.0, -1.0, math.inf):
        with pytest.raises(ValueError, match="margin must be a finite number > 0"):
            rj.default_step_cost(mdp, space, 0.3, margin=margin)


def test_a_value_set_per_feature_is_refused_not_flattened():
    # [[-2, -1, 0, 1], [-1, 0, 1, 2]] meant as one set per feature was read as the 8 values
    # -2..2 with repeats refused, and [[-2, -1], [0, 1]] as W = {-2, -1, 0, 1}, silently
    for values in ([[-2, -1], [0, 1]], np.zeros((1, 3))):
        with pytest.raises(ValueError, match="one list of numbers shared by every feature"):
            rj.RewardSpace(values, num_features=2)
    with pytest.raises(ValueError, match="must be numbers, got"):
        rj.RewardSpace(["low", "high"], num_features=2)
    assert rj.RewardSpace(np.array([1.0, -1.0]), num_features=2).values.tolist() == [1.0, -1.0]
