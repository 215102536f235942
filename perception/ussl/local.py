"""Local models of USSL: agglomerative clustering with the learned threshold (§9.5, (4.14)-(4.18)).

See :mod:`perception.ussl` for the method.
"""

from __future__ import annotations

import heapq
from typing import NamedTuple

import numpy as np


def similarity(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``s = 1 / (1 + ||a - b||)`` (4.14) along the last axis (broadcasting)."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    return 1.0 / (1.0 + np.sqrt((d * d).sum(axis=-1)))


def agglomerate(
    features: np.ndarray, sizes: np.ndarray, edges: np.ndarray, slack: float = 0.1
) -> tuple[np.ndarray, np.ndarray]:
    """Agglomerative clustering over a RAG with the learned merge threshold (4.14)-(4.18).

    Every cluster keeps a history of nearest-neighbour similarities: a superpixel's starts
    with its similarity to its most similar RAG neighbour, ``s_nn(i) = max_{j ~ i} s(i, j)``
    (4.14)-(4.15), and its threshold is the history mean (4.16). Adjacent pairs are visited
    best first; the pair ``(a, b)`` merges when ``s(a, b) >= min(mean H_a, mean H_b) -
    slack`` (4.17), i.e. when it is as similar as the looser of the two clusters has been
    internally. The merged cluster's history is ``H_a + H_b + [s(a, b)]`` (4.18); its
    feature is the size-weighted mean. Pairs between regions that differ fall well below
    both clusters' histories and are never merged, so the number of clusters is learned.

    Args:
        features: ``[n, F]`` node features.
        sizes: ``[n]`` positive node weights (pixel counts).
        edges: ``[E, 2]`` int adjacent node pairs.
        slack: Subtracted from the threshold (0: the plain history mean; the default 0.1
            lets a node whose nearest neighbour merged elsewhere first still join).

    Returns:
        ``(labels [n] int64 consecutive cluster ids, threshold [n] float)``: each node's
        cluster, and the final history mean of that cluster (NaN for isolated nodes).
    """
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
    e = e[e[:, 0] != e[:, 1]]
    parent = np.arange(n)
    if n == 0 or e.shape[0] == 0:
        return parent.astype(np.int64), np.full(n, np.nan)
    s0 = similarity(f[e[:, 0]], f[e[:, 1]])  # (4.14)
    nn = np.full(n, -np.inf)
    np.maximum.at(nn, e[:, 0], s0)
    np.maximum.at(nn, e[:, 1], s0)
    has = np.isfinite(nn)
    h_sum = np.where(has, nn, 0.0)  # (4.15): history sums and counts per cluster
    h_cnt = has.astype(float)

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
        thr = min(h_sum[a] / h_cnt[a], h_sum[b] / h_cnt[b]) - slack  # (4.16)
        if s_ab < thr:  # (4.17): not as similar as the clusters are inside
            continue
        wa, wb = size[a], size[b]  # merge b into a
        feat[a] = (wa * feat[a] + wb * feat[b]) / (wa + wb)
        size[a] = wa + wb
        h_sum[a] += h_sum[b] + s_ab  # (4.18)
        h_cnt[a] += h_cnt[b] + 1.0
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
            sims = similarity(feat[a][None], feat[cs])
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
    """

    features: np.ndarray
    sizes: np.ndarray
    window: np.ndarray
    starts: np.ndarray
    node_model: tuple[np.ndarray, ...]
