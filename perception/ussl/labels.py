"""Global labels of USSL: the local-model graph, pruning and components (§9.5, (4.19)).

See :mod:`perception.ussl` for the method.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.cluster.hierarchy import linkage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from perception.ussl.ranges import group_ranges, range_matched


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


def block_variances(
    features: np.ndarray, sizes: np.ndarray, labels: np.ndarray, blocks
) -> np.ndarray:
    """Within-label variance ``[B]`` of each feature block.

    ``v_b = sum_i w_i ||f_i,b - mu_{l(i), b}||^2 / sum_i w_i`` over the local models ``i``
    (features ``f_i``, pixel counts ``w_i``, label ``l(i)``, its size-weighted prototype
    ``mu``), for each block ``b`` (a ``(start, stop)`` column range). A block constant
    within every label gets the smallest positive variance among the others (1 if all
    are 0).

    Args:
        features: ``[Q, F]`` local-model features.
        sizes: ``[Q]`` positive pixel counts.
        labels: ``[Q]`` int labels ``>= 0``.
        blocks: ``B`` column ranges ``(start, stop)``.

    Returns:
        ``[B]`` positive variances.
    """
    f = np.asarray(features, dtype=float)
    w = np.asarray(sizes, dtype=float)
    g = np.asarray(labels, dtype=np.int64)
    if f.ndim != 2 or w.shape != (f.shape[0],) or g.shape != (f.shape[0],) or not len(g):
        raise ValueError(
            f"features [Q, F], sizes [Q], labels [Q] (Q >= 1) must match: "
            f"{f.shape}, {w.shape}, {g.shape}"
        )
    n = int(g.max()) + 1
    tot = np.bincount(g, weights=w, minlength=n)
    v = []
    for lo, hi in blocks:
        x = f[:, lo:hi]
        mu = np.stack([np.bincount(g, weights=w * x[:, j], minlength=n) for j in range(hi - lo)], 1)
        mu = mu / np.where(tot > 0, tot, 1.0)[:, None]
        v.append(float((w * ((x - mu[g]) ** 2).sum(axis=1)).sum() / w.sum()))
    v = np.asarray(v)
    pos = v[v > 1e-12]
    return np.where(v > 1e-12, v, pos.min() if pos.size else 1.0)


def weighted_means(group: np.ndarray, sizes: np.ndarray, feats: np.ndarray, n: int):
    """``(size [n], mean [n, F])``: each group's total size and the size-weighted mean of its
    members' features ``[Q, F]`` (``group`` ``[Q]`` in ``0 .. n - 1``)."""
    size = np.bincount(group, weights=sizes, minlength=n)
    cols = [
        np.bincount(group, weights=sizes * feats[:, j], minlength=n) for j in range(feats.shape[1])
    ]
    return size, np.stack(cols, axis=1) / size[:, None]


def _label_stats(feats, sizes, group, n, dist):
    """Prototypes ``[n, F]`` (size-weighted means), and the size-weighted mean and standard
    deviation ``[n]`` of each label's member-to-prototype distances ``d(f_i, mu_c)``."""
    w, proto = weighted_means(group, sizes, feats, n)
    d = dist(feats, proto[group])
    mean = np.bincount(group, weights=sizes * d, minlength=n) / w
    var = np.bincount(group, weights=sizes * (d - mean[group]) ** 2, minlength=n) / w
    return proto, mean, np.sqrt(np.maximum(var, 0.0))


def _check_groups(features, sizes, group, z: float, name: str):
    """``(features [Q, F], sizes [Q], group [Q])`` as float, float and int64 arrays, checked:
    matching shapes, positive sizes, a finite ``z >= 0``."""
    f = np.asarray(features, dtype=float)
    w = np.asarray(sizes, dtype=float)
    g = np.asarray(group, dtype=np.int64)
    if f.ndim != 2 or w.shape != (f.shape[0],) or g.shape != (f.shape[0],):
        raise ValueError(
            f"features [Q, F], sizes [Q], {name} [Q] must match: {f.shape}, {w.shape}, {g.shape}"
        )
    if np.any(w <= 0):
        raise ValueError("sizes must be positive")
    if not (np.isfinite(z) and z >= 0):
        raise ValueError(f"z must be finite and >= 0, got {z}")
    return f, w, g


def _euclid(a, b):
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    return np.sqrt((d * d).sum(axis=-1))


def merge_labels(
    features: np.ndarray,
    sizes: np.ndarray,
    labels: np.ndarray,
    z: float = 2.0,
    distance=None,
) -> np.ndarray:
    """Merge global labels whose prototypes are as close as their own members are.

    Label ``c`` has the local models ``i`` with ``labels[i] = c``, its prototype ``mu_c``
    (their size-weighted mean feature) and the distances ``d(f_i, mu_c)`` of its members
    to it, with size-weighted mean ``m_c`` and standard deviation ``sd_c``. Two labels
    ``a, b`` are one terrain seen by two chains of local models when ``d(mu_a, mu_b) <=
    m_c + z sd_c`` for both ``c = a, b``: the other prototype lies within the spread of the
    label's own members (a one-sided test at ``z`` standard deviations, as the
    ``"history"`` merge rule of :func:`perception.ussl.local.agglomerate`, on labels
    instead of superpixels; no constant). The closest pair passing the test merges first,
    the merged label's prototype and spread are recomputed, and so on until no pair
    passes. Both labels must accept: a loose label cannot take in a tight one's
    neighbour, and a label of one member (no spread) only merges with an identical one.

    Args:
        features: ``[Q, F]`` local-model features.
        sizes: ``[Q]`` positive pixel counts.
        labels: ``[Q]`` int global label (>= 0) of each local model.
        z: Standard deviations of the test (>= 0).
        distance: ``d(a, b)`` along the last axis, broadcasting (default: Euclidean).

    Returns:
        ``[Q]`` int64 merged labels, consecutive from 0 (the order of the input labels).
    """
    f, w, g = _check_groups(features, sizes, labels, z, "labels")
    if g.size == 0:
        return g.copy()
    if g.min() < 0:
        raise ValueError("labels must be >= 0")
    dist = _euclid if distance is None else distance
    _, g = np.unique(g, return_inverse=True)
    n = int(g.max()) + 1
    while n > 1:
        proto, mean, sd = _label_stats(f, w, g, n, dist)
        d = np.stack([dist(proto[i][None], proto) for i in range(n)])  # [n, n], by rows
        lim = mean + float(z) * sd
        ok = (d <= lim[:, None]) & (d <= lim[None, :])
        np.fill_diagonal(ok, False)
        if not ok.any():
            break
        a, b = np.unravel_index(int(np.argmin(np.where(ok, d, np.inf))), d.shape)
        a, b = min(a, b), max(a, b)
        g = np.where(g == b, a, g)
        g = np.where(g > b, g - 1, g)
        n -= 1
    return g.astype(np.int64)


def seed_components(
    features: np.ndarray,
    sizes: np.ndarray,
    component: np.ndarray,
    z: float = 2.0,
    distance=None,
) -> np.ndarray:
    """Group components, largest first, each joining the nearest group only within the spread.

    Every local model ``i`` lies at ``d_i = d(f_i, mu_{c(i)})`` from its component's
    size-weighted prototype; ``lim = m + z sd`` with ``m`` and ``sd`` the size-weighted mean
    and standard deviation of those ``d_i`` over the components of more than one model (how
    far a terrain's local models stray from their own chain). The components are visited
    by decreasing size: one whose prototype lies within ``lim`` of the nearest group's
    prototype joins that group (whose prototype becomes the size-weighted mean), any other
    starts a group of its own. A small component therefore joins only a group it is as
    close to as a chain's own members are, instead of the nearest large one however far.

    Args:
        features: ``[Q, F]`` local-model features.
        sizes: ``[Q]`` positive pixel counts.
        component: ``[Q]`` int component of each local model.
        z: Standard deviations of the spread.
        distance: ``d(a, b)`` along the last axis, broadcasting (default: Euclidean).

    Returns:
        ``[Q]`` int64 group of each local model, consecutive from 0.
    """
    f, w, comp = _check_groups(features, sizes, component, z, "component")
    _, comp = np.unique(comp, return_inverse=True)
    if comp.size == 0:
        return comp.astype(np.int64)
    dist = _euclid if distance is None else distance
    n = int(comp.max()) + 1
    proto, _, _ = _label_stats(f, w, comp, n, dist)
    size = np.bincount(comp, weights=w, minlength=n)
    d = dist(f, proto[comp])
    multi = np.bincount(comp, minlength=n)[comp] > 1
    if multi.any():
        m = np.average(d[multi], weights=w[multi])
        lim = m + float(z) * np.sqrt(np.average((d[multi] - m) ** 2, weights=w[multi]))
    else:
        lim = 0.0
    group = np.full(n, -1, dtype=np.int64)
    g_feat: list[np.ndarray] = []
    g_size: list[float] = []
    for c in np.argsort(-size, kind="stable"):
        if g_feat:
            dc = dist(proto[c][None], np.stack(g_feat))
            best = int(np.argmin(dc))
            if dc[best] <= lim:
                t = g_size[best] + size[c]
                g_feat[best] = (g_size[best] * g_feat[best] + size[c] * proto[c]) / t
                g_size[best] = t
                group[c] = best
                continue
        group[c] = len(g_feat)
        g_feat.append(proto[c].copy())
        g_size.append(float(size[c]))
    return group[comp]


def history_cut(heights: np.ndarray, history: np.ndarray, z: float) -> int:
    """How many merges of a dendrogram pass the history test.

    Merge ``i`` (height ``h_i``, in increasing order) passes while ``h_i <= m_i + z sd_i``,
    ``m_i`` and ``sd_i`` the mean and standard deviation of the history: the initial
    values (the items' nearest-neighbour distances, as (4.15)) and the heights of the merges
    before it ((4.18)); the first merge that fails and all after it are refused.

    Args:
        heights: ``[n - 1]`` non-decreasing merge heights.
        history: ``[k >= 1]`` initial history.
        z: Standard deviations of the test (>= 0).

    Returns:
        The number of merges kept, ``0 .. n - 1``.
    """
    h = np.asarray(heights, dtype=float).ravel()
    h0 = np.asarray(history, dtype=float).ravel()
    if h0.size == 0 or h.size == 0:
        return 0
    c = h0.size + np.arange(h.size)
    s = h0.sum() + np.concatenate([[0.0], np.cumsum(h)[:-1]])
    s2 = (h0 * h0).sum() + np.concatenate([[0.0], np.cumsum(h * h)[:-1]])
    m = s / c
    sd = np.sqrt(np.maximum(s2 / c - m * m, 0.0))
    bad = np.flatnonzero(h > m + float(z) * sd)
    return int(bad[0]) if bad.size else int(h.size)


def _scaled_pairs(sc: np.ndarray):
    """``(a, b) -> [n, k]`` Euclidean distances with column weights ``sc``."""
    from scipy.spatial.distance import cdist

    r = np.sqrt(sc)[None]
    return lambda a, b: cdist(a * r, b * r)


def _linkage_groups(dm: np.ndarray, z: float) -> np.ndarray:
    """Average linkage of a ``[n, n]`` dissimilarity matrix (``inf``: not comparable, such
    pairs keep their groups apart), cut by :func:`history_cut`; ``[n]`` group ids (the
    dendrogram node at the root of each item's group)."""
    from scipy.spatial.distance import squareform

    n = dm.shape[0]
    fin = np.isfinite(dm)
    big = (float(dm[fin].max()) if fin.any() else 1.0) * 1e12 + 1.0
    d = np.where(fin, dm, big)
    np.fill_diagonal(d, 0.0)
    off = np.where(np.eye(n, dtype=bool), np.inf, np.where(fin, dm, np.inf))
    nn = off.min(axis=1)
    nn = nn[np.isfinite(nn)]
    tree = linkage(squareform(d, checks=False), "average")
    keep = history_cut(tree[:, 2], nn, z) if nn.size else 0
    keep = min(keep, int(np.searchsorted(tree[:, 2], big / (n * n), side="left")))
    parent = np.arange(2 * n - 1)
    for i in range(keep):
        parent[int(tree[i, 0])] = parent[int(tree[i, 1])] = n + i
    root = np.arange(2 * n - 1)
    for i in range(2 * n - 2, -1, -1):  # parents come after children
        root[i] = root[parent[i]] if parent[i] != i else i
    return root[:n]


def cluster_components(
    features: np.ndarray,
    sizes: np.ndarray,
    component: np.ndarray,
    z: float = 3.0,
    scale: np.ndarray | None = None,
    max_items: int = 4000,
    by_range: tuple[np.ndarray, np.ndarray] | None = None,
    range_gate: bool = True,
) -> np.ndarray:
    """Group components by average linkage of their prototypes, cut by the history test.

    Each component ``c`` has the size-weighted prototype ``mu_c`` of its local models; in
    the metric ``d(x, y) = sqrt(sum_k s_k (x_k - y_k)^2)`` (``scale`` ``s``, e.g. the
    column weights of the within-component block variances) the prototypes are clustered
    by average linkage (the distance of two groups is the mean distance of their members),
    and the merges are kept in order of height while each passes :func:`history_cut`
    (history: every prototype's nearest-neighbour distance, then the heights kept). Two
    groups of one terrain join at about the distance of neighbouring prototypes; two
    terrains at a height far out in that history. A component links to the rest only
    through its features, so no single local model decides a join. Only the ``max_items``
    largest components are clustered (the linkage needs their pairwise distances); each
    other one joins the group of the nearest clustered prototype.

    With ``by_range`` the components are compared only at the ranges both were seen at
    (:func:`range_matched`, in the same metric): a component seen only near the robot and
    one seen only far away are never joined, and two that share ranges are compared there,
    not on means that mix near and far looks. A group joins another only when every pair
    of their components is comparable; a component beyond ``max_items`` joins the nearest
    comparable clustered one (the nearest by prototype when none is).

    Args:
        features: ``[Q, F]`` local-model features.
        sizes: ``[Q]`` positive pixel counts.
        component: ``[Q]`` int component of each local model.
        z: Standard deviations of the history test.
        scale: ``[F]`` non-negative column weights (default: all 1).
        max_items: Most components clustered by linkage (>= 2).
        by_range: Optional ``(sums [Q, B, F], counts [Q, B])``: each local model's
            feature sums and pixels per range bin (:class:`perception.ussl.StreamFitter`
            with ``bins``).
        range_gate: With ``by_range``, whether two components never seen at one range
            are kept apart (True) or compared on their prototypes (False).

    Returns:
        ``[Q]`` int64 group of each local model, consecutive from 0.
    """
    f, w, comp = _check_groups(features, sizes, component, z, "component")
    if int(max_items) < 2:
        raise ValueError(f"max_items must be >= 2, got {max_items}")
    sc = np.ones(f.shape[1]) if scale is None else np.asarray(scale, dtype=float).ravel()
    if sc.shape != (f.shape[1],) or np.any(sc < 0) or not np.all(np.isfinite(sc)):
        raise ValueError(f"scale must be [F={f.shape[1]}] finite and >= 0, got {sc.shape}")
    _, comp = np.unique(comp, return_inverse=True)
    if comp.size == 0:
        return comp.astype(np.int64)
    n = int(comp.max()) + 1
    size, proto = weighted_means(comp, w, f, n)
    x = proto * np.sqrt(sc)[None]
    top = np.sort(np.argsort(-size, kind="stable")[: int(max_items)])
    if by_range is not None:
        return _cluster_by_range(by_range, comp, n, top, x, sc, z, range_gate)
    group = np.arange(n)
    xt = x[top]
    near = cKDTree(xt)
    if top.size >= 3:
        nn = near.query(xt, k=2)[0][:, 1]
        tree = linkage(xt, "average")
        parent = np.arange(2 * top.size - 1)
        for i in range(history_cut(tree[:, 2], nn, z)):
            a, b = int(tree[i, 0]), int(tree[i, 1])
            parent[a] = parent[b] = top.size + i
        root = np.arange(2 * top.size - 1)
        for i in range(2 * top.size - 2, -1, -1):  # parents come after children
            root[i] = root[parent[i]] if parent[i] != i else i
        group[top] = root[: top.size]
    rest = np.setdiff1d(np.arange(n), top)
    if rest.size:
        group[rest] = group[top[near.query(x[rest])[1]]]
    _, group = np.unique(group, return_inverse=True)
    return group[comp].astype(np.int64)


def _cluster_by_range(by_range, comp, n, top, x, sc, z, gate: bool) -> np.ndarray:
    """:func:`cluster_components` with ``by_range``: ``[Q]`` group of each local model."""
    means, counts = group_ranges(by_range, comp, n)
    pairs, flat = _scaled_pairs(sc), _scaled_pairs(np.ones_like(sc))
    group = np.arange(n)
    if top.size >= 3:
        dm = range_matched(means[top], counts[top], pairs)
        if not gate:  # pairs never seen at one range: on their prototypes
            dm = np.where(np.isfinite(dm), dm, flat(x[top], x[top]))
        group[top] = n + _linkage_groups(dm, z)
    rest = np.setdiff1d(np.arange(n), top)
    if rest.size:
        d = range_matched(means[rest], counts[rest], pairs, others=(means[top], counts[top]))
        plain = np.argmin(flat(x[rest], x[top]), axis=1)
        seen = np.isfinite(d).any(axis=1)
        group[rest] = group[top[np.where(seen, np.argmin(d, axis=1), plain)]]
    _, group = np.unique(group, return_inverse=True)
    return group[comp].astype(np.int64)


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
