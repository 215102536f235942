"""Planner against a brute-force shortest path (§7)."""

import math

import numpy as np
import pytest
from scipy.sparse import lil_matrix
from scipy.sparse.csgraph import dijkstra

from rabrl_jax.nav.planning import path_cost, plan


def brute_force(cost, start, goal):
    """Dijkstra over the 8-connected grid graph with edge cost d * (c_a + c_b) / 2."""
    H, W = cost.shape
    g = lil_matrix((H * W, H * W))
    for r in range(H):
        for c in range(W):
            if not np.isfinite(cost[r, c]):
                continue
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    rr, cc = r + dr, c + dc
                    if (dr or dc) and 0 <= rr < H and 0 <= cc < W and np.isfinite(cost[rr, cc]):
                        d = math.sqrt(2) if dr and dc else 1.0
                        g[r * W + c, rr * W + cc] = d * (cost[r, c] + cost[rr, cc]) / 2
    dist = dijkstra(g.tocsr(), indices=start[0] * W + start[1])
    return dist[goal[0] * W + goal[1]]


@pytest.mark.parametrize("seed", range(6))
def test_plan_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    H, W = rng.integers(4, 9, 2)
    cost = rng.uniform(1.0, 5.0, (H, W))
    cost[rng.random((H, W)) < 0.2] = np.inf
    free = np.argwhere(np.isfinite(cost))
    start, goal = (tuple(free[i]) for i in rng.choice(len(free), 2, replace=False))
    best = brute_force(cost, start, goal)
    if not np.isfinite(best):
        with pytest.raises(ValueError, match="cannot be reached"):
            plan(cost, start, goal)
        return
    cells = plan(cost, start, goal)
    assert tuple(cells[0]) == start and tuple(cells[-1]) == goal
    assert np.all(np.abs(np.diff(cells, axis=0)).max(axis=1) == 1)
    assert np.all(np.isfinite(cost[cells[:, 0], cells[:, 1]]))
    assert path_cost(cost, cells) == pytest.approx(best, rel=1e-9)


def test_diagonal_costs_sqrt2():
    cost = np.full((3, 3), 2.0)
    cells = plan(cost, (0, 0), (2, 2))
    assert cells.tolist() == [[0, 0], [1, 1], [2, 2]]
    assert path_cost(cost, cells) == pytest.approx(2 * math.sqrt(2) * 2.0)


def test_plan_avoids_expensive_cells():
    cost = np.ones((5, 7))
    cost[1:4, 3] = 100.0
    cells = plan(cost, (2, 0), (2, 6))
    assert not any(r in (1, 2, 3) and c == 3 for r, c in cells)


def test_plan_errors():
    cost = np.ones((4, 4))
    cost[:, 2] = np.inf
    with pytest.raises(ValueError, match="cannot be reached"):
        plan(cost, (0, 0), (0, 3))
    with pytest.raises(ValueError, match="obstacle"):
        plan(cost, (0, 2), (0, 0))
    with pytest.raises(ValueError, match="obstacle"):
        plan(cost, (0, 0), (3, 2))
    with pytest.raises(ValueError, match="off the 4x4 map"):
        plan(cost, (0, 0), (4, 0))
    with pytest.raises(ValueError, match="positive"):
        plan(np.zeros((3, 3)), (0, 0), (1, 1))
    with pytest.raises(ValueError, match="\\[H, W\\]"):
        plan(np.ones(3), (0, 0), (1, 1))
    with pytest.raises(ValueError, match="\\(row, col\\)"):
        plan(np.ones((3, 3)), "a", (1, 1))


def test_nan_is_impassable_and_start_equals_goal():
    cost = np.ones((3, 3))
    cost[1, 1] = np.nan
    cells = plan(cost, (0, 0), (2, 2))
    assert [1, 1] not in cells.tolist()
    assert plan(cost, (0, 0), (0, 0)).tolist() == [[0, 0]]


def test_fractional_cells_are_refused_not_truncated():
    cost = np.ones((4, 4))
    with pytest.raises(ValueError, match="start must be a \\(row, col\\) pair of integers"):
        plan(cost, (0.9, 0), (3, 3))
    with pytest.raises(ValueError, match="goal must be a \\(row, col\\) pair of integers"):
        plan(cost, (0, 0), (3, 2.5))
    assert plan(cost, (0.0, 0.0), (3.0, 3.0)).tolist() == plan(cost, (0, 0), (3, 3)).tolist()
    with pytest.raises(ValueError, match="path cells must be integer"):
        path_cost(cost, [(0, 0), (0.5, 1)])
    with pytest.raises(ValueError, match="off the 4x4 map"):
        path_cost(cost, [(0, 0), (-1, 0)])  # not the last row by negative indexing
    assert path_cost(cost, [(0.0, 0.0), (0.0, 1.0)]) == path_cost(cost, [(0, 0), (0, 1)])


def test_path_cost_of_a_repeated_cell_is_that_of_the_move_alone():
    # a stop in a recorded track moves nowhere: it was counted as a straight move of cost
    # cost(s) (5.05 against 2.53 for the same path without the repeat)
    cost = np.array([[2.0, 3.0, 5.0], [1.0, 1.0, 1.0]])
    once = path_cost(cost, [(0, 0), (0, 1), (1, 2)])
    assert once == pytest.approx((2 + 3) / 2 + math.sqrt(2) * (3 + 1) / 2)
    assert path_cost(cost, [(0, 0), (0, 0), (0, 1), (0, 1), (1, 2)]) == once
    assert path_cost(cost, [(1, 1), (1, 1)]) == 0.0


def test_path_cost_of_a_demonstration():
    import rabrl_jax as rj

    cost = np.array([[2.0, 3.0, 5.0], [1.0, 1.0, 1.0]])
    cells = [(0, 0), (0, 1), (1, 2)]
    assert path_cost(cost, rj.Demonstration(cells)) == path_cost(cost, cells)
