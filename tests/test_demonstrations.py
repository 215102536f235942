"""Pose tracks to cells (§1)."""

import warnings

import numpy as np
import pytest

import rabrl_jax as rj
from rabrl_jax.engine.demonstrations import line_cells


def test_from_poses_drops_repeats_and_maps_cells():
    xy = [(0.1, 0.1), (0.2, 0.3), (0.6, 0.1), (1.1, 0.6), (1.2, 0.7)]
    d = rj.Demonstration.from_poses(xy, resolution=0.5, shape=(4, 4))
    # x -> column, y -> row; repeats (0.1,0.1)/(0.2,0.3) and (1.1,0.6)/(1.2,0.7) dropped
    np.testing.assert_array_equal(d.cells, [(0, 0), (0, 1), (1, 2)])


def test_from_poses_origin_and_gap_filling_8():
    xy = np.array([(10.0, 20.0), (13.2, 21.1)])  # cells (0,0) -> (1,3): a gap
    d = rj.Demonstration.from_poses(xy, resolution=1.0, origin=(10.0, 20.0))
    cells = d.cells
    assert tuple(cells[0]) == (0, 0) and tuple(cells[-1]) == (1, 3)
    steps = np.abs(np.diff(cells, axis=0))
    assert np.all(steps.max(1) == 1)  # every step to an 8-neighbour
    assert len(cells) == 4  # the Chebyshev distance plus one


@pytest.mark.parametrize("a,b", [((0, 0), (3, 5)), ((4, 1), (0, 0)), ((2, 2), (2, -3))])
@pytest.mark.parametrize("connectivity", [4, 8])
def test_line_cells_are_neighbour_steps(a, b, connectivity):
    cells = np.array(line_cells(a, b, connectivity))
    assert tuple(cells[0]) == a and tuple(cells[-1]) == b
    steps = np.abs(np.diff(cells, axis=0))
    if connectivity == 8:
        assert np.all(steps.max(1) == 1)
        assert len(cells) == max(abs(b[0] - a[0]), abs(b[1] - a[1])) + 1
    else:
        assert np.all(steps.sum(1) == 1)
        assert len(cells) == abs(b[0] - a[0]) + abs(b[1] - a[1]) + 1


def test_from_poses_errors():
    with pytest.raises(ValueError, match=r"pose 1 at \(x=5.000, y=0.000\) m is off the 4x4 map"):
        rj.Demonstration.from_poses([(0, 0), (5, 0)], resolution=1.0, shape=(4, 4))
    with pytest.raises(ValueError, match="NaN"):
        rj.Demonstration.from_poses([(0, 0), (np.nan, 0)], resolution=1.0)
    with pytest.raises(ValueError, match="stays in one cell"):
        rj.Demonstration.from_poses([(0.1, 0.1), (0.2, 0.2)], resolution=1.0)
    with pytest.raises(ValueError, match="resolution"):
        rj.Demonstration.from_poses([(0, 0), (1, 1)], resolution=0.0)


def test_pose_track_through_an_obstacle_is_an_error_not_a_detour():
    pas = np.ones((3, 3), bool)
    pas[1, 1] = False
    mdp = rj.GridMDP(np.zeros((3, 3, 1)), pas)
    d = rj.Demonstration.from_poses([(0.5, 0.5), (2.5, 2.5)], resolution=1.0, shape=(3, 3))
    with pytest.raises(ValueError, match="impassable"):
        mdp.validate(d)


def test_pose_track_with_passable_names_the_pose_in_metres():
    """QA 9: with the map's passable mask, a pose on an obstacle or a straight fill through one
    is refused naming the pose(s) in metres, not only the cell."""
    pas = np.ones((3, 3), bool)
    pas[1, 1] = False
    kw = dict(resolution=1.0, origin=(10.0, 20.0), passable=pas)
    with pytest.raises(ValueError, match=r"pose 1 at \(x=11.500, y=21.500\) m, cell \(1, 1\)"):
        rj.Demonstration.from_poses([(10.5, 20.5), (11.5, 21.5), (12.5, 22.5)], **kw)
    with pytest.raises(
        ValueError,
        match=r"from pose 0 at \(x=10.500, y=20.500\) m, cell \(0, 0\), to pose 2 at "
        r"\(x=12.500, y=22.500\) m, cell \(2, 2\) crosses the obstacle cell \(1, 1\)",
    ):
        rj.Demonstration.from_poses([(10.5, 20.5), (10.6, 20.6), (12.5, 22.5)], **kw)
    # around it: the same cells as without the mask
    around = [(10.5, 20.5), (11.5, 20.5), (12.5, 20.5), (12.5, 21.5), (12.5, 22.5)]
    d = rj.Demonstration.from_poses(around, **kw)
    e = rj.Demonstration.from_poses(around, resolution=1.0, origin=(10.0, 20.0), shape=(3, 3))
    assert d == e and d.cells.tolist() == [[0, 0], [0, 1], [0, 2], [1, 2], [2, 2]]
    with pytest.raises(ValueError, match="differs from passable"):
        rj.Demonstration.from_poses(around, resolution=1.0, shape=(4, 3), passable=pas)


@pytest.mark.parametrize("connectivity", [8, 4])
def test_from_poses_warns_about_a_long_gap_it_fills(connectivity):
    """A dropout in the pose track (consecutive poses more than ``GAP_WARN_MOVES`` moves
    apart) is filled along a straight line with a warning naming the poses; a dense track and
    ``warn_gap=0`` do not warn; the path is the same either way."""
    from rabrl_jax.engine.demonstrations import GAP_WARN_MOVES

    dense = [(0.25 + 0.5 * k, 0.25) for k in range(8)]
    jump = dense + [(0.25 + 0.5 * (7 + GAP_WARN_MOVES + 1), 0.25)]
    kw = dict(resolution=0.5, connectivity=connectivity)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rj.Demonstration.from_poses(dense, **kw)
        quiet = rj.Demonstration.from_poses(jump, warn_gap=0, **kw)
        rj.Demonstration.from_poses(jump, warn_gap=GAP_WARN_MOVES + 1, **kw)
    msg = rf"1 gap\(s\) of more than {GAP_WARN_MOVES} moves .* {GAP_WARN_MOVES + 1} moves"
    with pytest.warns(RuntimeWarning, match=msg + r" \(~5\.5 m\), from pose 7 at .* to pose 8"):
        loud = rj.Demonstration.from_poses(jump, **kw)
    assert loud == quiet and len(loud) == 8 + GAP_WARN_MOVES + 1


def test_one_demonstrations_cells_given_alone_are_that_demonstration():
    """``[(2, 0), (2, 1), ...]`` not wrapped in a list is one demonstration (as a ``[T, 2]``
    array is), not a list of demonstrations of shape (2,); lists of demonstrations stay so."""
    from rabrl_jax.engine.mdp import as_demo_list

    cells = [(2, 0), (2, 1), (2, 2)]
    for given in (cells, tuple(cells), [list(c) for c in cells], [np.array(c) for c in cells]):
        (d,) = as_demo_list(given)
        np.testing.assert_array_equal(d.cells, np.array(cells))
    two = as_demo_list([[(0, 0), (0, 1)], [(1, 0), (1, 1)]])  # two demonstrations of 2 cells
    assert [len(d) for d in two] == [2, 2]
    assert len(as_demo_list([rj.Demonstration(cells), cells])) == 2
    with pytest.raises(ValueError, match="no demonstrations given"):
        as_demo_list([])
    with pytest.raises(ValueError, match=r"shape \[T, 2\]"):
        as_demo_list([(2, 0, 1), (2, 1, 1)])
