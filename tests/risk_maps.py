"""Shared maps and plain-loop references of the CVaR tests (§11.1)."""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

import rabrl_jax as rj


def ru_cvar(c, p, alpha):
    """Rockafellar-Uryasev: min over sigma (attained at a support value)."""
    c, p = np.asarray(c, float), np.asarray(p, float) / np.sum(p)
    return min(s + np.sum(p * np.maximum(c - s, 0.0)) / alpha for s in c)


def village_like():
    """10 x 12: asphalt row 2 (demonstrated), mud block rows 5-7 cols 4-7, grass elsewhere,
    one obstacle; returns ``(mdp, labels)`` (test_monitor and test_risk_layers share it, so XLA
    compiles its programs once)."""
    lab = np.zeros((10, 12), int)
    lab[2, :] = 1
    lab[5:8, 4:8] = 2
    pas = np.ones((10, 12), bool)
    pas[0, 5] = False
    return rj.GridMDP(np.eye(3)[lab], pas, resolution=0.5, origin=(1.0, 2.0)), lab


def two_route_map():
    """Start (2, 0), goal (2, 6), 4-connected. Short route: row 2 through five mud cells
    (6 moves); long route: up column 0, along row 0, down column 6 (10 moves), all asphalt."""
    H, W = 5, 7
    feat = np.zeros((H, W, 2))
    feat[..., 0] = 1.0  # asphalt
    pas = np.zeros((H, W), bool)
    pas[2, :] = pas[0, :] = True
    pas[:3, 0] = pas[:3, 6] = True
    feat[2, 1:6] = (0.0, 1.0)  # mud
    return rj.GridMDP(feat, pas, connectivity=4)


# Two weight vectors: mud is as good as asphalt (p = 0.9) or much worse (w_mud = -4, p = 0.1).
# With reference 0 and c_min 1: asphalt costs 1, mud 1 or 5. Short route: 5 mud + 1 asphalt
# cell entered = 6 or 26; long route: 10 under both. CVaR_a(short) = (2.6 + 6 (a - 0.1)) / a
# for a >= 0.1 (26 below), = 10 at a = 0.5: the long route wins below 0.5, the short above.
SUPPORT = (np.array([[0.0, 0.0], [0.0, -4.0]]), np.array([0.9, 0.1]))


def brute_cost(feat, w, path, ref, move_cost="entered"):
    """Plain loop: sum over moves of length * cost(cell entered) (or the endpoint mean)."""
    total = 0.0
    for (r0, c0), (r1, c1) in zip(path[:-1], path[1:], strict=True):
        ln = math.hypot(r1 - r0, c1 - c0)
        c_in = max(ref - float(feat[r1, c1] @ w), 0.0) + 1.0
        c_out = max(ref - float(feat[r0, c0] @ w), 0.0) + 1.0
        total += ln * (c_in if move_cost == "entered" else 0.5 * (c_in + c_out))
    return total


def entered_dijkstra(cost, start, goal, offsets):
    """Reference planner for the §11.1 cost: each move costs length * cost(entered)."""
    H, W = cost.shape
    rows, cols, vals = [], [], []
    for r in range(H):
        for c in range(W):
            for dr, dc in offsets:
                u, v = r + dr, c + dc
                if (
                    0 <= u < H
                    and 0 <= v < W
                    and np.isfinite(cost[u, v])
                    and np.isfinite(cost[r, c])
                ):
                    rows.append(r * W + c)
                    cols.append(u * W + v)
                    vals.append(math.hypot(dr, dc) * cost[u, v])
    g = csr_matrix((vals, (rows, cols)), shape=(H * W, H * W))
    d = dijkstra(g, indices=start[0] * W + start[1])
    return d[goal[0] * W + goal[1]]
