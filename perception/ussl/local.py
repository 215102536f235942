"""Local models of USSL: agglomerative clustering with the learned threshold (§9.5, (4.14)-(4.18)).

See :mod:`perception.ussl` for the method.
"""

from __future__ import annotations

import heapq
from typing import NamedTuple

import numpy as np

MERGE_RULES = ("looser", "history", "stream")


def similarity(a: np.ndarray, b: np.ndarray, distance=None) -> np.ndarray:
    """``s = 1 / (1 + d(a, b))`` (4.14) along the last axis (broadcasting); ``d`` is the
    Euclidean norm unless a ``distance(a, b)`` function is given."""
    if distance is not None:
        return 1.0 / (1.0 + distance(a, b))
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    return 1.0 / (1.0 + np.sqrt((d * d).sum(axis=-1)))


def _check_graph(features, sizes, edges, slack: float, rule: str):
    """``(features [n, F], sizes [n], edges [E, 2])`` as arrays, or ValueError."""
    f = np.asarray(features, dtype=float)
    w = np.asarray(sizes, dtype=float)
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    n = f.shape[0]
    if f.ndim != 2 or w.shape != (n,):
        raise ValueError(f"features [n, F] and sizes [n] must match, got {f.shape}, {w.shape}")
    if np.any(w <= 0):
        raise ValueError("sizes must be positive")
    if e.size and (e.min() < 0 or e.max() >= n):
        raise ValueError("edges refer to nodes out of range")
    if not np.isfinite(slack):
        raise ValueError(f"slack must be finite, got {slack}")
    if rule not in MERGE_RULES:
        raise ValueError(f"rule must be one of {MERGE_RULES}, got {rule!r}")
    return f, w, e


def agglomerate(
    features: np.ndarray,
    sizes: np.ndarray,
    edges: np.ndarray,
    slack: float = 0.1,
    rule: str = "looser",
    distance=None,
    z: float = 2.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Agglomerative clustering over a RAG with the learned merge threshold (4.14)-(4.18).

    Every cluster keeps a history of nearest-neighbour similarities: a superpixel's starts
    with its similarity to its most similar RAG neighbour, ``s_nn(i) = max_{j ~ i} s(i, j)``
    (4.14)-(4.15), and its threshold is the history mean (4.16). Adjacent pairs are visited
    best first. With ``rule="looser"`` the pair ``(a, b)`` merges when ``s(a, b) >=
    min(mean H_a, mean H_b) - slack`` (4.17), i.e. when it is as similar as the looser of
    the two clusters has been internally. With ``rule="history"`` the pair merges when
    ``s(a, b)`` is not significantly below either cluster's history: ``s(a, b) >= mean(H_c)
    - z * std(H_c)`` for both ``c = a, b`` (a one-sided test at ``z`` standard deviations;
    a history of one value borrows the spread of ``H_a + H_b``; ``slack`` is ignored). A
    loose cluster cannot take in what a tight neighbour would refuse, and the margin
    scales with the histories' own spread instead of being a constant on the compressed
    ``1 / (1 + d)`` scale. With ``rule="stream"`` there is one history for the whole graph
    (every node's ``s_nn``, then every merge's similarity): the best pair merges while its
    similarity is at least that history's mean, and the clustering stops at the first pair
    that is not (all others are less similar); one threshold for every cluster, learned
    from the graph itself, no slack. The
    merged cluster's history is ``H_a + H_b + [s(a, b)]`` (4.18); its feature is the
    size-weighted mean. Pairs between regions that differ fall well below both clusters'
    histories and are never merged, so the number of clusters is learned.

    Args:
        features: ``[n, F]`` node features.
        sizes: ``[n]`` positive node weights (pixel counts).
        edges: ``[E, 2]`` int adjacent node pairs.
        slack: Subtracted from the ``"looser"`` threshold (0: the plain history mean; 0.1
            lets a node whose nearest neighbour merged elsewhere first still join).
        rule: ``"looser"``, ``"history"`` or ``"stream"`` (see above).
        z: Standard deviations of the ``"history"`` test.
        distance: ``d(a, b)`` of features along the last axis (default: Euclidean).

    Returns:
        ``(labels [n] int64 consecutive cluster ids, threshold [n] float)``: each node's
        cluster, and the final history mean of that cluster (NaN for isolated nodes).
    """
    f, w, e = _check_graph(features, sizes, edges, slack, rule)
    n = f.shape[0]
    by_history = rule == "history"
    stream = rule == "stream"
    e = e[e[:, 0] != e[:, 1]]
    parent = np.arange(n)
    if n == 0 or e.shape[0] == 0:
        return parent.astype(np.int64), np.full(n, np.nan)
    s0 = similarity(f[e[:, 0]], f[e[:, 1]], distance)  # (4.14)
    nn = np.full(n, -np.inf)
    np.maximum.at(nn, e[:, 0], s0)
    np.maximum.at(nn, e[:, 1], s0)
    has = np.isfinite(nn)
    h_sum = np.where(has, nn, 0.0)  # (4.15): history sums and counts per cluster
    h_cnt = has.astype(float)
    h_sq = h_sum**2
    g_sum, g_cnt = float(h_sum.sum()), float(h_cnt.sum())

    feat = f.copy()
    size = w.copy()
    nbrs: list[set[int]] = [set() for _ in range(n)]
    for a, b in e.tolist():
        nbrs[a].add(b)
        nbrs[b].add(a)
    version = np.zeros(n, dtype=np.int64)
    heap = [(-float(s), int(a), int(b), 0, 0) for (a, b), s in zip(e, s0, strict=True)]
    heapq.heapify(heap)
    alive = np.ones(n, dtype=bool)
    while heap:
        neg, a, b, va, vb = heapq.heappop(heap)
        if not (alive[a] and alive[b]) or va != version[a] or vb != version[b]:
            continue  # stale entry: a cluster changed since
        s_ab = -neg
        if stream:  # (4.16)-(4.17) on the graph's one history
            if s_ab < g_sum / g_cnt:
                break
            g_sum, g_cnt = g_sum + s_ab, g_cnt + 1.0
            thr = -np.inf
        elif by_history:  # (4.16)-(4.17) as a test against each history
            thr = _history_threshold(h_sum, h_sq, h_cnt, a, b, z)
        else:
            thr = min(h_sum[a] / h_cnt[a], h_sum[b] / h_cnt[b]) - slack  # (4.16)
        if s_ab < thr:  # (4.17): not as similar as the clusters are inside
            continue
        wa, wb = size[a], size[b]  # merge b into a
        feat[a] = (wa * feat[a] + wb * feat[b]) / (wa + wb)
        size[a] = wa + wb
        h_sum[a] += h_sum[b] + s_ab  # (4.18)
        h_cnt[a] += h_cnt[b] + 1.0
        h_sq[a] += h_sq[b] + s_ab * s_ab
        alive[b] = False
        parent[b] = a
        version[a] += 1
        nb = nbrs[b]
        nbrs[b] = set()
        for c in nb:
            nbrs[c].discard(b)
            if c != a:
                nbrs[c].add(a)
        nbrs[a] |= nb
        nbrs[a] -= {a, b}
        if nbrs[a]:
            cs = list(nbrs[a])
            sims = similarity(feat[a][None], feat[cs], distance)
            for c, s in zip(cs, sims.tolist(), strict=True):
                lo, hi = (a, c) if a < c else (c, a)
                heapq.heappush(heap, (-s, lo, hi, int(version[lo]), int(version[hi])))
    root = parent.copy()
    while True:
        nxt = root[root]
        if np.array_equal(nxt, root):
            break
        root = nxt
    _, labels = np.unique(root, return_inverse=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        thr = np.where(
            h_cnt[root] > 0, h_sum[root] / np.where(h_cnt[root] > 0, h_cnt[root], 1), np.nan
        )
    return labels.astype(np.int64), thr


def _sd(total: float, sq: float, n: float) -> float:
    """Sample standard deviation from a sum, a sum of squares and a count (0 for n < 2)."""
    if n < 2:
        return 0.0
    return float(np.sqrt(max(sq - total * total / n, 0.0) / (n - 1.0)))


def _history_threshold(h_sum, h_sq, h_cnt, a: int, b: int, z: float) -> float:
    """``max_c mean(H_c) - z * std(H_c)`` over ``c = a, b``; a one-value history uses the
    standard deviation of ``H_a + H_b``."""
    pooled = _sd(h_sum[a] + h_sum[b], h_sq[a] + h_sq[b], h_cnt[a] + h_cnt[b])
    out = -np.inf
    for c in (a, b):
        sd = _sd(h_sum[c], h_sq[c], h_cnt[c]) if h_cnt[c] >= 2 else pooled
        out = max(out, h_sum[c] / h_cnt[c] - z * sd)
    return out


def window_starts(n_frames: int, p: int) -> np.ndarray:
    """First frame of each sliding window of ``p`` frames, one every ``p / 2`` frames.

    A last window ending at the final frame is added when the regular ones stop short of it;
    a stream shorter than ``p`` is one window.

    Args:
        n_frames: Stream length ``N >= 1``.
        p: Window length (even, >= 2).

    Returns:
        ``[K]`` int64 start frames.
    """
    if int(n_frames) < 1:
        raise ValueError(f"n_frames must be >= 1, got {n_frames}")
    if int(p) < 2 or int(p) % 2:
        raise ValueError(f"window length p must be even and >= 2, got {p}")
    n, p = int(n_frames), int(p)
    if n <= p:
        return np.array([0], dtype=np.int64)
    starts = list(range(0, n - p + 1, p // 2))
    if starts[-1] + p < n:
        starts.append(n - p)
    return np.asarray(starts, dtype=np.int64)


class LocalModels(NamedTuple):
    """The local models of all windows.

    Attributes:
        features: ``[Q, F]`` pixel-weighted mean feature of each local model.
        sizes: ``[Q]`` pixel counts.
        window: ``[Q]`` window index of each model.
        starts: ``[K]`` first frame of each window.
        node_model: per window, ``[n_k]`` model id (global numbering) of each of its nodes
            (the window's superpixels, frame by frame).
        range_sums: ``[Q, B, F]`` sums of each model's pixels' features per range bin
            (each pixel carries its superpixel's feature), when the fitter was given range
            bins; else None.
        range_counts: ``[Q, B]`` pixels of each model per range bin, or None.
    """

    features: np.ndarray
    sizes: np.ndarray
    window: np.ndarray
    starts: np.ndarray
    node_model: tuple[np.ndarray, ...]
    range_sums: np.ndarray | None = None
    range_counts: np.ndarray | None = None
