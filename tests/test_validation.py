"""User-facing validation (engine/validation.py): grid cells are refused, never truncated."""

import numpy as np
import pytest

import rabrl_jax as rj
from rabrl_jax.engine.validation import check_cell, integral_cells

PASSABLE = np.array([[True, True, False], [True, True, True]])


@pytest.mark.parametrize(
    "cell",
    [(1, 2), [1, 2], (np.int64(1), np.int32(2)), (1.0, 2.0), np.array([1, 2]), np.array([1.0, 2])],
)
def test_check_cell_accepts_integers_and_integral_floats(cell):
    r, c = check_cell(PASSABLE, cell, "start")
    assert (r, c) == (1, 2) and type(r) is int and type(c) is int


@pytest.mark.parametrize(
    "cell",
    [(0.9, 0), (1, 1.5), (np.float64(0.5), 0), (np.nan, 0), (np.inf, 1), (True, 0),
     ("1", "0"), (1,), (1, 0, 0), 3, None],
)  # fmt: skip
def test_check_cell_refuses_what_is_not_a_pair_of_integers(cell):
    with pytest.raises(ValueError, match=r"start must be a \(row, col\) pair of integers"):
        check_cell(PASSABLE, cell, "start")


def test_check_cell_bounds_obstacles_and_a_grid():
    with pytest.raises(ValueError, match=r"goal \(2, 0\) is off the 2x3 map"):
        check_cell(PASSABLE, (2, 0), "goal")
    with pytest.raises(ValueError, match=r"goal \(0, -1\) is off the 2x3 map"):
        check_cell(PASSABLE, (0, -1), "goal")
    with pytest.raises(ValueError, match=r"goal \(0, 2\) is impassable \(an obstacle\)"):
        check_cell(PASSABLE, (0, 2), "goal")
    mdp = rj.GridMDP(np.ones((2, 3, 1)), PASSABLE)
    assert check_cell(mdp, (0, 1), "goal") == (0, 1)
    with pytest.raises(ValueError, match="impassable"):
        check_cell(mdp, (0, 2), "goal")


def test_integral_cells():
    out = integral_cells([[1.0, 2.0], [3.0, 4.0]], "path cells")
    assert out.dtype == np.int64 and out.tolist() == [[1, 2], [3, 4]]
    for bad in ([[1.5, 2.0]], [[np.nan, 0.0]], [[True, False]], [["1", "2"]]):
        with pytest.raises(ValueError, match="path cells must be integer"):
            integral_cells(bad, "path cells")


def test_beta_and_epsilon_that_are_no_numbers_are_named():
    # None read as NaN ('beta must be finite and >= 0, got [nan]'), True as 1.0 (silently), a
    # list or a complex raised float()'s TypeError
    from rabrl_jax.engine.validation import check_beta, check_betas, check_epsilon

    assert check_beta(0.3) == 0.3 and check_beta(np.float32(0.5)) == 0.5
    for bad in (None, True, [0.1, 0.3], 1j, "x"):
        with pytest.raises(ValueError, match=r"beta must be one finite number >= 0, got"):
            check_beta(bad)
    for bad in (None, True, [True, False], 1j):
        with pytest.raises(ValueError, match=r"beta must be a number >= 0 or a 1-D array"):
            check_betas(bad)
        with pytest.raises(ValueError, match=r"epsilon must be a number in \[0, 1\] or a 1-D"):
            check_epsilon(bad)
    np.testing.assert_array_equal(check_betas([0.1, 0.3])[0], [0.1, 0.3])
    space = rj.RewardSpace([-1, 0, 1], 2)
    mdp = rj.GridMDP(np.eye(2)[[[0, 1, 0]]])
    with pytest.raises(ValueError, match="got None"):
        rj.discrete_posterior(mdp, [rj.Demonstration([(0, 0), (0, 1)])], space, beta=None)
