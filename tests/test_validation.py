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
