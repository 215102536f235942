"""Least-cost path planning on a costmap (§7).

The planner is scikit-image's minimum-cost-path search (:class:`skimage.graph.MCP_Geometric`)
on the 8-connected grid. A move between neighbouring cells ``a`` and ``b`` costs
``d(a, b) * (cost(a) + cost(b)) / 2`` with ``d = 1`` for straight and ``d = sqrt(2)`` for
diagonal moves, so that on a uniform costmap a diagonal move costs ``sqrt(2)`` times the cell
cost. Cells with an infinite (or NaN) cost are lethal and never entered. Unknown cells (never
observed, §7) are planned through at the cost they carry: :func:`rabrl_jax.costmap` with
``unknown=`` gives them the risk-averse cost, and :func:`rabrl_jax.load_costmap` the file's
``unknown_cost``.
"""

from __future__ import annotations

import math

import numpy as np
from skimage.graph import MCP_Geometric

from rabrl_jax.engine.validation import check_cell, integral_cells, path_array

__all__ = ["plan", "path_cost"]


def _as_cost(costmap) -> np.ndarray:
    cost = getattr(costmap, "cost", costmap)
    c = np.asarray(cost, dtype=np.float64)
    if c.ndim != 2 or min(c.shape) < 1:
        raise ValueError(f"the costmap must be a non-empty [H, W] array, got shape {c.shape}")
    finite = np.isfinite(c)
    if np.any(c[finite] <= 0):
        raise ValueError("costmap costs must be positive (use inf for lethal cells)")
    return np.where(finite, c, np.inf)


def plan(costmap, start, goal) -> np.ndarray:
    """Least-cost 8-connected path from ``start`` to ``goal`` (§7).

    Args:
      costmap: ``[H, W]`` positive costs with ``inf`` (or NaN) for lethal cells, e.g. from
        :func:`rabrl_jax.costmap`, or an object with a ``cost`` attribute (a loaded costmap
        file, whose unknown cells hold their risk-averse cost).
      start: ``(row, col)``.
      goal: ``(row, col)``.

    Returns:
      ``[T, 2]`` int64 cells ``(row, col)``, start first and goal last, each step to one of
      the 8 neighbours.

    Raises:
      ValueError: when the start or goal is off the map or on a lethal cell, or the goal cannot
        be reached from the start.
    """
    cost = _as_cost(costmap)
    s = check_cell(np.isfinite(cost), start, "start")
    g = check_cell(np.isfinite(cost), goal, "goal")
    if s == g:
        return np.array([s], dtype=np.int64)
    mcp = MCP_Geometric(cost, fully_connected=True)
    cum, _ = mcp.find_costs([s], [g])
    if not np.isfinite(cum[g]):
        raise ValueError(f"the goal {g} cannot be reached from the start {s}")
    return np.asarray(mcp.traceback(g), dtype=np.int64).reshape(-1, 2)


def path_cost(costmap, cells) -> float:
    """The planner's cost of a path: ``sum_t d_t (cost(s_t) + cost(s_{t+1})) / 2``.

    ``d_t`` is the step's length: 1 straight, ``sqrt(2)`` diagonal, 0 for a cell that repeats
    the one before it (a stop in a recorded track moves nowhere and costs nothing, as
    :func:`rabrl_jax.path_length` counts it).

    Args:
      costmap: ``[H, W]`` costs.
      cells: ``[T, 2]`` cells, each step to a neighbour (or a repeat of the cell).

    Returns:
      The total cost (``inf`` if the path enters a lethal cell).

    Raises:
      ValueError: on a non-integral cell (never truncated), a cell off the map or a step
        that is not to a neighbour.
    """
    cost = _as_cost(costmap)
    p = integral_cells(path_array(cells), "path cells").reshape(-1, 2)
    H, W = cost.shape
    off = (p[:, 0] < 0) | (p[:, 0] >= H) | (p[:, 1] < 0) | (p[:, 1] >= W)
    if off.any():
        t = int(np.argmax(off))
        raise ValueError(f"path cell {t} {tuple(p[t].tolist())} is off the {H}x{W} map")
    c = cost[p[:, 0], p[:, 1]]
    steps = np.abs(np.diff(p, axis=0))
    if np.any(steps.max(axis=1, initial=0) > 1):
        raise ValueError("path steps must go to one of the 8 neighbours")
    d = np.array([0.0, 1.0, math.sqrt(2.0)])[steps.sum(axis=1)]
    return float(np.sum(d * (c[:-1] + c[1:]) / 2.0))
