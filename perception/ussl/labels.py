"""Global labels of USSL: the local-model graph, pruning and components (§9.5, (4.19)).

See :mod:`perception.ussl` for the method.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components


def prune_edges(
    edges: np.ndarray,
    weights: np.ndarray,
    n_vertices: int,
    delta: float,
    group: np.ndarray | None = None,
    majority: bool = False,
) -> np.ndarray:
    """Which edges of the global graph survive the pruning (4.19).

    The share of edge ``(a, b)`` at ``a`` is ``w_ab / sum_c w_ac`` over ``a``'s edges ``(a,
    c)`` with ``c`` in the same group as ``b`` (the same window; with ``group=None``, over
    all of ``a``'s edges). An edge is kept when its share is at least ``delta`` at both ends:
    a small model that straddles two large ones cannot bridge them. With ``majority`` an
    edge must also hold more than half of the shared pixels at both ends: each local model
    is joined to at most one model of each overlapping window, the one most of its pixels
    go to, and only when that model's pixels come mostly from it. A local model that mixes
    two terrains (its pixels split between two models of the next window, none holding a
    majority) then joins neither, so it cannot fuse them into one label.

    Args:
        edges: ``[E, 2]`` int vertex pairs.
        weights: ``[E]`` positive weights (shared pixels).
        n_vertices: Number of vertices.
        delta: Pruning threshold in ``[0, 1]``.
        group: Optional ``[n_vertices]`` int group (window) of each vertex.

    Returns:
        ``[E]`` bool, the edge is kept.
    """
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    wt = np.asarray(weights, dtype=float).ravel()
    if wt.shape[0] != e.shape[0]:
        raise ValueError(f"{e.shape[0]} edges but {wt.shape[0]} weights")
    if not (np.isfinite(delta) and 0.0 <= delta <= 1.0):
        raise ValueError(f"delta must be in [0, 1], got {delta}")
    if np.any(wt < 0) or not np.all(np.isfinite(wt)):
        raise ValueError("edge weights must be finite and non-negative")
    if e.size and (e.min() < 0 or e.max() >= int(n_vertices)):
        raise ValueError("edges refer to vertices out of range")
    if e.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    g = np.zeros(int(n_vertices), dtype=np.int64) if group is None else np.asarray(group)
    if g.shape != (int(n_vertices),):
        raise ValueError(f"group must be [n_vertices={n_vertices}], got shape {g.shape}")
    ng = int(g.max()) + 1
    # total weight per (vertex, group of the other end), over the pairs that occur only
    # (a dense [n_vertices * groups] table grows with the square of the stream's length)
    key_a = e[:, 0] * ng + g[e[:, 1]]
    key_b = e[:, 1] * ng + g[e[:, 0]]
    keys, inv = np.unique(np.concatenate([key_a, key_b]), return_inverse=True)
    tot = np.bincount(inv, weights=np.concatenate([wt, wt]), minlength=keys.size)
    tot_a, tot_b = tot[inv[: e.shape[0]]], tot[inv[e.shape[0] :]]
    with np.errstate(invalid="ignore", divide="ignore"):
        share_a = np.where(tot_a > 0, wt / np.where(tot_a > 0, tot_a, 1), 0.0)
        share_b = np.where(tot_b > 0, wt / np.where(tot_b > 0, tot_b, 1), 0.0)
    keep = (np.minimum(share_a, share_b) >= float(delta)) & (wt > 0)
    if majority:
        keep &= np.minimum(share_a, share_b) > 0.5
    return keep


def global_labels(
    edges: np.ndarray,
    weights: np.ndarray,
    n_vertices: int,
    delta: float,
    group: np.ndarray | None = None,
    majority: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Global labels: connected components of the pruned local-model graph (§9.5).

    Args:
        edges, weights, n_vertices, delta, group, majority: as for :func:`prune_edges`.

    Returns:
        ``(labels [n_vertices] int64 component ids 0 .. L - 1, kept [E] bool)``.
    """
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    kept = prune_edges(e, weights, n_vertices, delta, group, majority)
    n = int(n_vertices)
    k = e[kept]
    adj = coo_matrix((np.ones(len(k)), (k[:, 0], k[:, 1])), shape=(n, n))
    _, labels = connected_components(adj, directed=False)
    return labels.astype(np.int64), kept


class GlobalGraph(NamedTuple):
    """The global label graph of a stream.

    Attributes:
        edges: ``[E, 2]`` local-model pairs of overlapping windows.
        weights: ``[E]`` shared pixels.
        kept: ``[E]`` bool, the edge survived the pruning (4.19).
        component: ``[Q]`` connected component of each local model.
        label_of_model: ``[Q]`` final global label of each local model (after small
            components were folded into the nearest label).
    """

    edges: np.ndarray
    weights: np.ndarray
    kept: np.ndarray
    component: np.ndarray
    label_of_model: np.ndarray
