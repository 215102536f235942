"""Unsupervised semantic scene labeling (USSL) of image streams (§9.5, (4.14)-(4.19)).

A stream-based segmenter that learns the number of labels itself:

1. **Superpixels and features.** Every frame is cut into SLIC superpixels
   (``skimage.segmentation.slic``); each superpixel gets a feature vector from a pluggable
   :class:`FeatureExtractor`. The default, :class:`ColourTextureFeatures`, concatenates the
   mean colour in CIE Lab, per-channel Lab colour histograms and a uniform local binary
   pattern histogram (``skimage.feature.local_binary_pattern``), all computed for every
   superpixel at once with ``np.bincount``.
2. **Local models.** Sliding windows of ``p`` frames start every ``p / 2`` frames. Within a
   window the superpixels of all its frames are clustered agglomeratively over a region
   adjacency graph (RAG): spatial neighbours within a frame, and between consecutive frames
   each superpixel and the superpixel it overlaps most. The similarity of two clusters is
   ``s(i, j) = 1 / (1 + ||phi_i - phi_j||)`` (4.14) of their pixel-weighted mean features.
   The merge threshold is learned: every cluster keeps a history of nearest-neighbour
   similarities, starting with each superpixel's ``s_nn(i) = max_{j ~ i} s(i, j)`` (4.15);
   its mean is the cluster's threshold (4.16). Adjacent pairs are visited best first and
   merge while their similarity is at least the looser of the two history means, less a
   small ``slack`` (4.17); the merged cluster's history is both histories plus the merge
   similarity (4.18). (Without the slack a superpixel whose nearest neighbour merged
   elsewhere first can never reach its own threshold again and stays a singleton.) Pairs
   across regions that differ fall below both histories and never merge; the clusters of a
   window are its local models. See :func:`agglomerate`.
3. **Global labels.** A graph whose vertices are all local models; two local models of
   overlapping windows are joined by an edge weighted by the number of pixels they share in
   the shared frames. An edge is pruned when its share of the weight is below ``delta`` at
   either end, the share at vertex ``a`` being ``w_ab`` over the total weight of ``a``'s
   edges into ``b``'s window (4.19). Each connected component
   (``scipy.sparse.csgraph.connected_components``) is one global label, whose feature
   vector is the pixel-weighted mean of its local models'. Labels covering less than
   ``min_label_fraction`` of the pixels are folded into the nearest remaining label.
4. **Classification.** Superpixels of new frames (and of the stream itself, see
   :func:`fit_stream`) take the nearest global label in feature space.

Pure numpy / scipy / scikit-image; no ``jax``.
"""

from __future__ import annotations

import heapq
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from skimage.color import rgb2lab
from skimage.feature import local_binary_pattern
from skimage.segmentation import slic

__all__ = [
    "ColourTextureFeatures",
    "FeatureExtractor",
    "FrameSuperpixels",
    "GlobalGraph",
    "LocalModels",
    "USSLConfig",
    "USSLModel",
    "USSLResult",
    "StreamFitter",
    "agglomerate",
    "fit_model",
    "fit_stream",
    "frame_superpixels",
    "global_labels",
    "prune_edges",
    "rag_edges",
    "similarity",
    "temporal_edges",
    "window_starts",
]


# ----------------------------------------------------------------------------------------------
# Features


@runtime_checkable
class FeatureExtractor(Protocol):
    """Per-superpixel features of one frame (the pluggable interface; CNN features fit here).

    An extractor is called as ``extractor(image, segments, n_segments)`` with an ``[h, w, 3]``
    uint8 RGB image and ``[h, w]`` int superpixel ids in ``[0, n_segments)`` (every id
    present), and returns ``[n_segments, F]`` finite float features. ``dim`` is ``F``.
    """

    @property
    def dim(self) -> int: ...

    def __call__(self, image: np.ndarray, segments: np.ndarray, n_segments: int) -> np.ndarray: ...


def _segment_hist(segments: np.ndarray, bins: np.ndarray, n_seg: int, n_bins: int) -> np.ndarray:
    """Normalised histogram ``[n_seg, n_bins]`` of integer ``bins`` per segment."""
    h = np.bincount(
        (segments.ravel() * n_bins + bins.ravel()).astype(np.int64), minlength=n_seg * n_bins
    ).reshape(n_seg, n_bins)
    return h / np.maximum(h.sum(axis=1, keepdims=True), 1)


@dataclass(frozen=True)
class ColourTextureFeatures:
    """Mean Lab colour, Lab colour histograms and a uniform LBP histogram (§9.5).

    The feature vector of a superpixel is the concatenation of

    * ``mean_weight * (L, a, b) / 100`` (mean colour in CIE Lab), ``[3]``;
    * ``hist_weight *`` the normalised histograms of L (over ``[0, 100]``), a and b (over
      ``[-lab_range, lab_range]``, clipped), ``hist_bins`` bins each, ``[3 * hist_bins]``;
    * ``lbp_weight *`` the normalised histogram of the rotation-invariant uniform local
      binary pattern of the lightness with ``lbp_points`` neighbours at ``lbp_radius``
      pixels, ``[lbp_points + 2]``.

    Attributes:
        hist_bins: Bins per Lab channel (>= 2).
        lab_range: Half-range of the a and b histograms.
        lbp_points: LBP neighbours ``P`` (>= 4).
        lbp_radius: LBP radius (> 0).
        mean_weight: Weight of the mean colour block.
        hist_weight: Weight of the colour histogram block.
        lbp_weight: Weight of the LBP block.
    """

    hist_bins: int = 8
    lab_range: float = 60.0
    lbp_points: int = 8
    lbp_radius: float = 1.0
    mean_weight: float = 2.0
    hist_weight: float = 0.5
    lbp_weight: float = 1.0

    def __post_init__(self) -> None:
        if int(self.hist_bins) < 2:
            raise ValueError(f"hist_bins must be >= 2, got {self.hist_bins}")
        if int(self.lbp_points) < 4:
            raise ValueError(f"lbp_points must be >= 4, got {self.lbp_points}")
        if not (self.lbp_radius > 0 and self.lab_range > 0):
            raise ValueError("lbp_radius and lab_range must be positive")
        for name in ("mean_weight", "hist_weight", "lbp_weight"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {v}")

    @property
    def dim(self) -> int:
        """Feature length ``F = 3 + 3 * hist_bins + lbp_points + 2``."""
        return 3 + 3 * int(self.hist_bins) + int(self.lbp_points) + 2

    def __call__(self, image: np.ndarray, segments: np.ndarray, n_segments: int) -> np.ndarray:
        """Features ``[n_segments, F]`` of the superpixels ``segments [h, w]`` of ``image``."""
        lab = rgb2lab(image)
        seg = segments.ravel()
        n = int(n_segments)
        size = np.maximum(np.bincount(seg, minlength=n), 1)
        mean = np.stack(
            [np.bincount(seg, lab[..., c].ravel(), minlength=n) / size for c in range(3)], axis=1
        )
        nb = int(self.hist_bins)
        lo = np.array([0.0, -self.lab_range, -self.lab_range])
        hi = np.array([100.0, self.lab_range, self.lab_range])
        q = np.clip(((lab - lo) / (hi - lo) * nb).astype(np.int64), 0, nb - 1)
        hists = [_segment_hist(segments, q[..., c], n, nb) for c in range(3)]
        gray = np.clip(lab[..., 0] * 2.55, 0, 255).astype(np.uint8)
        p = int(self.lbp_points)
        lbp = local_binary_pattern(gray, p, float(self.lbp_radius), method="uniform")
        lbp_h = _segment_hist(segments, lbp.astype(np.int64), n, p + 2)
        return np.concatenate(
            [self.mean_weight * mean / 100.0]
            + [self.hist_weight * h for h in hists]
            + [self.lbp_weight * lbp_h],
            axis=1,
        )


# ----------------------------------------------------------------------------------------------
# Frames and region adjacency


class FrameSuperpixels(NamedTuple):
    """One frame's superpixels.

    Attributes:
        segments: ``[h, w]`` int64 superpixel ids ``0 .. n - 1`` (all present).
        features: ``[n, F]`` float features.
        sizes: ``[n]`` int64 pixel counts.
        edges: ``[E, 2]`` int64 spatially adjacent pairs ``(i, j)``, ``i < j``.
    """

    segments: np.ndarray
    features: np.ndarray
    sizes: np.ndarray
    edges: np.ndarray

    @property
    def n(self) -> int:
        """Number of superpixels."""
        return int(self.sizes.shape[0])


def rag_edges(segments: np.ndarray) -> np.ndarray:
    """Region adjacency graph of a segment image (4-neighbourhood).

    Args:
        segments: ``[h, w]`` int ids in ``[0, n)``.

    Returns:
        ``[E, 2]`` int64 unique pairs ``(i, j)``, ``i < j``, of segments that touch.
    """
    s = np.asarray(segments, dtype=np.int64)
    if s.ndim != 2:
        raise ValueError(f"segments must be [h, w], got shape {s.shape}")
    a = np.concatenate([s[:, :-1].ravel(), s[:-1, :].ravel()])
    b = np.concatenate([s[:, 1:].ravel(), s[1:, :].ravel()])
    diff = a != b
    lo, hi = np.minimum(a[diff], b[diff]), np.maximum(a[diff], b[diff])
    n = int(s.max()) + 1 if s.size else 0
    codes = np.unique(lo * n + hi)
    return np.stack([codes // max(n, 1), codes % max(n, 1)], axis=1).astype(np.int64)


def temporal_edges(seg_a: np.ndarray, seg_b: np.ndarray) -> np.ndarray:
    """Edges between the superpixels of two consecutive frames.

    Each superpixel is joined to the superpixel of the other frame that covers most of its
    pixel positions (in both directions).

    Args:
        seg_a: ``[h, w]`` ids ``0 .. n_a - 1`` of the earlier frame.
        seg_b: ``[h, w]`` ids ``0 .. n_b - 1`` of the later frame.

    Returns:
        ``[E, 2]`` int64 unique pairs ``(i in a, j in b)``.
    """
    a, b = np.asarray(seg_a).ravel(), np.asarray(seg_b).ravel()
    if a.shape != b.shape:
        raise ValueError("consecutive frames must have the same size")
    na, nb = int(a.max()) + 1, int(b.max()) + 1
    joint = np.bincount(a * nb + b, minlength=na * nb).reshape(na, nb)
    fwd = np.stack([np.arange(na), joint.argmax(axis=1)], axis=1)
    bwd = np.stack([joint.argmax(axis=0), np.arange(nb)], axis=1)
    pairs = np.concatenate([fwd, bwd])
    return np.unique(pairs, axis=0).astype(np.int64)


def frame_superpixels(
    image: np.ndarray,
    extractor: FeatureExtractor | None = None,
    n_segments: int = 150,
    compactness: float = 10.0,
) -> FrameSuperpixels:
    """SLIC superpixels of one frame, their features, sizes and spatial RAG edges.

    Args:
        image: ``[h, w, 3]`` uint8 RGB.
        extractor: The feature extractor (default :class:`ColourTextureFeatures`).
        n_segments: Approximate number of SLIC superpixels.
        compactness: SLIC compactness.

    Returns:
        The :class:`FrameSuperpixels`.
    """
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"image must be [h, w, 3] RGB, got shape {img.shape}")
    if img.dtype != np.uint8:
        raise ValueError(f"image must be uint8, got dtype {img.dtype}")
    ext = ColourTextureFeatures() if extractor is None else extractor
    raw = slic(img, n_segments=int(n_segments), compactness=float(compactness), start_label=0)
    _, seg = np.unique(raw, return_inverse=True)
    seg = seg.reshape(raw.shape).astype(np.int64)
    n = int(seg.max()) + 1
    feats = np.asarray(ext(img, seg, n), dtype=float)
    if feats.shape != (n, ext.dim) or not np.all(np.isfinite(feats)):
        raise ValueError(
            f"feature extractor returned shape {feats.shape} (want {(n, ext.dim)}) or non-finite"
        )
    sizes = np.bincount(seg.ravel(), minlength=n).astype(np.int64)
    return FrameSuperpixels(seg, feats, sizes, rag_edges(seg))


# ----------------------------------------------------------------------------------------------
# Local models: agglomerative clustering with the learned threshold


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


# ----------------------------------------------------------------------------------------------
# Global labels


def prune_edges(
    edges: np.ndarray,
    weights: np.ndarray,
    n_vertices: int,
    delta: float,
    group: np.ndarray | None = None,
) -> np.ndarray:
    """Which edges of the global graph survive the pruning (4.19).

    The share of edge ``(a, b)`` at ``a`` is ``w_ab / sum_c w_ac`` over ``a``'s edges ``(a,
    c)`` with ``c`` in the same group as ``b`` (the same window; with ``group=None``, over
    all of ``a``'s edges). An edge is kept when its share is at least ``delta`` at both ends:
    a small model that straddles two large ones cannot bridge them.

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
    return (np.minimum(share_a, share_b) >= float(delta)) & (wt > 0)


def global_labels(
    edges: np.ndarray,
    weights: np.ndarray,
    n_vertices: int,
    delta: float,
    group: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Global labels: connected components of the pruned local-model graph (§9.5).

    Args:
        edges, weights, n_vertices, delta, group: as for :func:`prune_edges`.

    Returns:
        ``(labels [n_vertices] int64 component ids 0 .. L - 1, kept [E] bool)``.
    """
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    kept = prune_edges(e, weights, n_vertices, delta, group)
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


# ----------------------------------------------------------------------------------------------
# Model, configuration, stream fitting


@dataclass(frozen=True)
class USSLConfig:
    """USSL settings.

    Attributes:
        n_segments: Approximate SLIC superpixels per frame.
        compactness: SLIC compactness.
        window: Window length ``p`` in frames (even, >= 2); windows start every ``p / 2``.
        delta: Edge pruning threshold of the global graph (4.19), in ``[0, 1]``.
        min_label_fraction: Global labels with less than this fraction of all local-model
            pixels are folded into the nearest other label (0 keeps all).
        temporal: Join superpixels of consecutive frames in the window RAG.
        slack: Subtracted from the learned merge threshold (see :func:`agglomerate`): a
            superpixel whose nearest neighbour merged elsewhere first can still join.
    """

    n_segments: int = 150
    compactness: float = 10.0
    window: int = 6
    delta: float = 0.1
    min_label_fraction: float = 0.005
    temporal: bool = True
    slack: float = 0.1

    def __post_init__(self) -> None:
        if int(self.n_segments) < 2:
            raise ValueError(f"n_segments must be >= 2, got {self.n_segments}")
        if not self.compactness > 0:
            raise ValueError(f"compactness must be positive, got {self.compactness}")
        if int(self.window) < 2 or int(self.window) % 2:
            raise ValueError(f"window must be even and >= 2, got {self.window}")
        if not 0.0 <= self.delta <= 1.0:
            raise ValueError(f"delta must be in [0, 1], got {self.delta}")
        if not 0.0 <= self.min_label_fraction < 1.0:
            raise ValueError(f"min_label_fraction must be in [0, 1), got {self.min_label_fraction}")


@dataclass(frozen=True, eq=False)
class USSLModel:
    """A learned USSL model: the global labels' feature vectors.

    Attributes:
        features: ``[L, F]`` feature vector of each global label.
        sizes: ``[L]`` pixels of each label's local models.
        config: The settings it was learned with.
        extractor: The feature extractor.
    """

    features: np.ndarray
    sizes: np.ndarray
    config: USSLConfig
    extractor: FeatureExtractor = field(default_factory=ColourTextureFeatures)

    @property
    def n_labels(self) -> int:
        """Number of global labels ``L``."""
        return int(self.features.shape[0])

    def classify_features(self, features: np.ndarray) -> np.ndarray:
        """Nearest global label ``[n]`` of feature vectors ``[n, F]`` (squared L2)."""
        x = np.asarray(features, dtype=float)
        if x.ndim != 2 or x.shape[1] != self.features.shape[1]:
            raise ValueError(f"features must be [n, {self.features.shape[1]}], got {x.shape}")
        c = self.features
        d = (x * x).sum(1)[:, None] - 2.0 * x @ c.T + (c * c).sum(1)[None, :]
        return np.argmin(d, axis=1).astype(np.int64)

    def classify_superpixels(self, sp: FrameSuperpixels) -> np.ndarray:
        """Label image ``[h, w]`` of a frame's superpixels."""
        return self.classify_features(sp.features)[sp.segments]

    def classify(self, image: np.ndarray) -> np.ndarray:
        """Label image ``[h, w]`` int64 of a new RGB frame (nearest global label)."""
        sp = frame_superpixels(
            image, self.extractor, self.config.n_segments, self.config.compactness
        )
        return self.classify_superpixels(sp)


@dataclass(frozen=True, eq=False)
class USSLResult:
    """Result of :func:`fit_stream` on ``N`` frames.

    Attributes:
        model: The learned :class:`USSLModel`.
        labels: ``[N, h, w]`` int64 label images of the stream, each superpixel classified by
            the nearest global label.
        local: The :class:`LocalModels`.
        graph: The :class:`GlobalGraph`.
        seconds: Wall time of the whole fit (superpixels, features, clustering, labels).
        frames_per_second: ``N / seconds``.
    """

    model: USSLModel
    labels: np.ndarray
    local: LocalModels
    graph: GlobalGraph
    seconds: float
    frames_per_second: float

    @property
    def n_labels(self) -> int:
        """Number of global labels learned."""
        return self.model.n_labels


def _window_graph(frames: Sequence[FrameSuperpixels], temporal: bool):
    """Stack a window's superpixels: features, sizes, RAG edges, node offsets."""
    offs = np.cumsum([0] + [fr.n for fr in frames])
    feats = np.concatenate([fr.features for fr in frames])
    sizes = np.concatenate([fr.sizes for fr in frames]).astype(float)
    edges = [fr.edges + offs[t] for t, fr in enumerate(frames)]
    if temporal:
        for t in range(len(frames) - 1):
            te = temporal_edges(frames[t].segments, frames[t + 1].segments)
            edges.append(te + np.array([offs[t], offs[t + 1]]))
    return feats, sizes, np.concatenate(edges).reshape(-1, 2), offs


def _weighted_means(group: np.ndarray, sizes: np.ndarray, feats: np.ndarray, n: int):
    size = np.bincount(group, weights=sizes, minlength=n)
    mf = np.stack(
        [
            np.bincount(group, weights=sizes * feats[:, j], minlength=n)
            for j in range(feats.shape[1])
        ],
        axis=1,
    )
    return size, mf / size[:, None]


class StreamFitter:
    """USSL fitted frame by frame with bounded memory (§9.5).

    Keeps only the superpixels of the last ``p`` frames (one window) and the local-model
    images of the last window; every completed window adds its local models (4.14)-(4.18)
    and its edges to the previous window's models (shared pixels of the shared frames).
    :meth:`finish` adds the last window (ending at the final frame, as
    :func:`window_starts`), prunes the global graph (4.19) and returns the model. The
    result is the same as clustering the whole stream at once.

    Args:
        config: :class:`USSLConfig`.
        extractor: The :class:`FeatureExtractor`.
        keep_nodes: Keep every window's node-to-model map (``LocalModels.node_model``);
            off for long streams.
    """

    def __init__(self, config: USSLConfig, extractor: FeatureExtractor, keep_nodes: bool = False):
        self.config, self.extractor, self.keep_nodes = config, extractor, keep_nodes
        self.p = int(config.window)
        self.buffer: list[tuple[int, FrameSuperpixels]] = []
        self.n_frames = 0
        self.shape: tuple[int, int] | None = None
        self._next = 0
        self._starts: list[int] = []
        self._feats: list[np.ndarray] = []
        self._sizes: list[np.ndarray] = []
        self._win: list[np.ndarray] = []
        self._nodes: list[np.ndarray] = []
        self._edges: list[np.ndarray] = []
        self._weights: list[np.ndarray] = []
        self._prev_images: dict[int, np.ndarray] = {}
        self._q = 0

    def add_image(self, image: np.ndarray) -> FrameSuperpixels:
        """Cut a frame into superpixels and add it; returns its :class:`FrameSuperpixels`."""
        cfg = self.config
        sp = frame_superpixels(image, self.extractor, cfg.n_segments, cfg.compactness)
        self.add(sp)
        return sp

    def add(self, sp: FrameSuperpixels) -> None:
        """Add the next frame's superpixels."""
        if self.shape is None:
            self.shape = sp.segments.shape
        elif sp.segments.shape != self.shape:
            raise ValueError(
                f"frame {self.n_frames} has size {sp.segments.shape}, not {self.shape}"
            )
        self.buffer.append((self.n_frames, sp))
        self.n_frames += 1
        if len(self.buffer) > self.p:
            self.buffer.pop(0)
        while self._next + self.p <= self.n_frames:
            self._window(self._next, self.p)
            self._next += self.p // 2

    def _window(self, s: int, p: int) -> None:
        frames = [sp for t, sp in self.buffer if s <= t < s + p]
        f, w, e, offs = _window_graph(frames, self.config.temporal)
        lab, _ = agglomerate(f, w, e, self.config.slack)
        m = int(lab.max()) + 1
        size, mf = _weighted_means(lab, w, f, m)
        k = len(self._starts)
        self._starts.append(s)
        self._feats.append(mf)
        self._sizes.append(size)
        self._win.append(np.full(m, k))
        if self.keep_nodes:
            self._nodes.append(lab + self._q)
        images = {
            s + i: (lab + self._q)[offs[i] : offs[i + 1]][fr.segments]
            for i, fr in enumerate(frames)
        }
        self._q += m
        shared = sorted(set(self._prev_images) & set(images))
        if shared:
            a = np.concatenate([self._prev_images[t].ravel() for t in shared])
            b = np.concatenate([images[t].ravel() for t in shared])
            codes, cnt = np.unique(a * self._q + b, return_counts=True)
            self._edges.append(np.stack([codes // self._q, codes % self._q], axis=1))
            self._weights.append(cnt.astype(float))
        self._prev_images = images

    def finish(self) -> tuple[USSLModel, LocalModels, GlobalGraph]:
        """The last window, the global labels and the model."""
        n, p = self.n_frames, self.p
        if n == 0:
            raise ValueError("empty image stream")
        if n < p:
            self._window(0, n)
        elif self._starts[-1] + p < n:
            self._window(n - p, p)
        local = LocalModels(
            np.concatenate(self._feats),
            np.concatenate(self._sizes),
            np.concatenate(self._win).astype(np.int64),
            np.asarray(self._starts, dtype=np.int64),
            tuple(self._nodes),
        )
        if self._edges:
            edges = np.concatenate(self._edges).astype(np.int64)
            weights = np.concatenate(self._weights)
        else:
            edges, weights = np.zeros((0, 2), dtype=np.int64), np.zeros(0)
        graph = _global_graph(local, edges, weights, self.config)
        n_l = int(graph.label_of_model.max()) + 1
        size, feat = _weighted_means(graph.label_of_model, local.sizes, local.features, n_l)
        self.buffer, self._prev_images = [], {}
        return USSLModel(feat, size, self.config, self.extractor), local, graph


def _global_graph(local: LocalModels, edges, weights, config: USSLConfig) -> GlobalGraph:
    q = local.features.shape[0]
    comp, kept = global_labels(edges, weights, q, config.delta, local.window)
    n_c = int(comp.max()) + 1
    size, feat = _weighted_means(comp, local.sizes, local.features, n_c)
    big = size >= config.min_label_fraction * size.sum()
    if not big.any():
        big[np.argmax(size)] = True
    # fold small components into the nearest big one (by feature)
    bf = feat[big]
    nearest = np.empty(feat.shape[0], dtype=np.int64)
    for i in range(0, feat.shape[0], 512):  # in blocks: [512, n_big, F] at a time
        d = ((feat[i : i + 512, None, :] - bf[None]) ** 2).sum(-1)
        nearest[i : i + 512] = np.argmin(d, axis=1)
    target = np.flatnonzero(big)[nearest]
    target[big] = np.flatnonzero(big)
    _, final = np.unique(target, return_inverse=True)
    label_of_model = final[comp].astype(np.int64)
    return GlobalGraph(edges.astype(np.int64), weights, kept, comp, label_of_model)


def fit_model(
    images: Iterable[np.ndarray],
    config: USSLConfig | None = None,
    extractor: FeatureExtractor | None = None,
) -> tuple[USSLModel, int, float]:
    """Learn the USSL model from a stream without keeping it (bounded memory, §9.5).

    Args:
        images: RGB frames ``[h, w, 3]`` uint8 of one size, any number ``N >= 1`` (a
            generator: only one window of superpixels is held at a time).
        config: :class:`USSLConfig` (default settings when None).
        extractor: The :class:`FeatureExtractor` (default :class:`ColourTextureFeatures`).

    Returns:
        ``(model, N, seconds)``; label frames with :meth:`USSLModel.classify`.
    """
    cfg = USSLConfig() if config is None else config
    ext = ColourTextureFeatures() if extractor is None else extractor
    if not isinstance(ext, FeatureExtractor):
        raise TypeError("extractor must have a dim and be callable(image, segments, n)")
    t0 = time.perf_counter()
    fitter = StreamFitter(cfg, ext)
    for img in images:
        fitter.add_image(img)
    model, _, _ = fitter.finish()
    return model, fitter.n_frames, time.perf_counter() - t0


def fit_stream(
    images: Iterable[np.ndarray],
    config: USSLConfig | None = None,
    extractor: FeatureExtractor | None = None,
) -> USSLResult:
    """Learn USSL labels from an image stream and label the stream (§9.5).

    Args:
        images: ``N >= 1`` RGB frames ``[h, w, 3]`` uint8 of one size (an iterable: frames
            are cut into superpixels as they come).
        config: :class:`USSLConfig` (default settings when None).
        extractor: The :class:`FeatureExtractor` (default :class:`ColourTextureFeatures`).

    Returns:
        The :class:`USSLResult`; its ``labels`` are the nearest-global-label classification of
        every frame's superpixels.
    """
    cfg = USSLConfig() if config is None else config
    ext = ColourTextureFeatures() if extractor is None else extractor
    if not isinstance(ext, FeatureExtractor):
        raise TypeError("extractor must have a dim and be callable(image, segments, n)")
    t0 = time.perf_counter()
    fitter = StreamFitter(cfg, ext, keep_nodes=True)
    frames = [fitter.add_image(img) for img in images]
    model, local, graph = fitter.finish()
    labels = np.stack([model.classify_superpixels(fr) for fr in frames])
    seconds = time.perf_counter() - t0
    return USSLResult(model, labels, local, graph, seconds, len(frames) / max(seconds, 1e-9))
