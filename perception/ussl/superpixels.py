"""Frames, superpixels and region adjacency of USSL (§9.5).

See :mod:`perception.ussl` for the method.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from skimage.segmentation import slic

from perception.ussl.features import ColourTextureFeatures, FeatureExtractor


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
