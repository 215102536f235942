"""Frames, superpixels and region adjacency of USSL (§9.5).

See :mod:`perception.ussl` for the method.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from skimage.measure import label as connected_label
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
    fine_rows: tuple[int, int] | None = None,
    fine_factor: float = 4.0,
    fine_flat: float = 1.0,
) -> FrameSuperpixels:
    """SLIC superpixels of one frame, their features, sizes and spatial RAG edges.

    With ``fine_rows = (r0, r1)`` the rows ``r0 <= r < r1`` (the far ground near the
    horizon, where a superpixel of the whole frame's size spans metres of ground and
    several terrains) are cut on their own by SLIC into superpixels ``fine_factor`` times
    smaller in area: ``ceil(fine_factor * n_segments * (r1 - r0) / h)`` of them, with a
    vertical step counting ``fine_flat`` times a horizontal one (SLIC's ``spacing``; > 1:
    flat superpixels, fewer rows and so less range each for the same pixels). The
    frame's superpixels that the band cuts become one superpixel per connected piece.

    Args:
        image: ``[h, w, 3]`` uint8 RGB.
        extractor: The feature extractor (default :class:`ColourTextureFeatures`).
        n_segments: Approximate number of SLIC superpixels.
        compactness: SLIC compactness.
        fine_rows: Optional ``(r0, r1)`` band of rows cut finer; None or an empty band:
            one SLIC over the frame.
        fine_factor: How many times smaller (in area) the band's superpixels are (>= 1).
        fine_flat: Weight of a vertical step against a horizontal one in the band (> 0).

    Returns:
        The :class:`FrameSuperpixels`.
    """
    coarse, fine = frame_superpixel_pair(
        image, extractor, n_segments, compactness, fine_rows, fine_factor, False, fine_flat
    )
    return coarse if fine is None else fine


def frame_superpixel_pair(
    image: np.ndarray,
    extractor: FeatureExtractor | None = None,
    n_segments: int = 150,
    compactness: float = 10.0,
    fine_rows: tuple[int, int] | None = None,
    fine_factor: float = 4.0,
    coarse: bool = True,
    fine_flat: float = 1.0,
) -> tuple[FrameSuperpixels | None, FrameSuperpixels | None]:
    """The frame's superpixels and, with a band, the same cut finer in the band (one SLIC
    of the frame for both; see :func:`frame_superpixels`).

    Args:
        image, extractor, n_segments, compactness, fine_rows, fine_factor, fine_flat: As
            for :func:`frame_superpixels`.
        coarse: Whether to describe the frame's own superpixels when there is a band.

    Returns:
        ``(plain, fine)``: ``plain`` the frame's SLIC superpixels (None when ``coarse`` is
        False and there is a band), ``fine`` those with the band cut finer (None without
        a band).
    """
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"image must be [h, w, 3] RGB, got shape {img.shape}")
    if img.dtype != np.uint8:
        raise ValueError(f"image must be uint8, got dtype {img.dtype}")
    band = _band(fine_rows, img.shape[0], fine_factor)
    if not (np.isfinite(fine_flat) and fine_flat > 0):
        raise ValueError(f"fine_flat must be finite and positive, got {fine_flat}")
    ext = ColourTextureFeatures() if extractor is None else extractor
    raw = slic(img, n_segments=int(n_segments), compactness=float(compactness), start_label=0)
    if band is None:
        return _describe(img, raw, ext), None
    r0, r1 = band
    n_fine = int(np.ceil(fine_factor * n_segments * (r1 - r0) / img.shape[0]))
    cut = slic(
        img[r0:r1], n_segments=n_fine, compactness=float(compactness), start_label=0,
        spacing=np.array([float(fine_flat), 1.0]),
    )  # fmt: skip
    both = raw.astype(np.int64)
    both[r0:r1] = cut + raw.max() + 1
    both = connected_label(both, background=-1, connectivity=1)
    return (_describe(img, raw, ext) if coarse else None), _describe(img, both, ext)


def _describe(img: np.ndarray, raw: np.ndarray, ext: FeatureExtractor) -> FrameSuperpixels:
    """Consecutive ids, features, sizes and RAG edges of a raw segment image."""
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


def _band(fine_rows, h: int, factor: float) -> tuple[int, int] | None:
    """The checked ``(r0, r1)`` of ``fine_rows`` clipped to ``[0, h]``; None if empty."""
    if fine_rows is None:
        return None
    if len(fine_rows) != 2 or not (np.isfinite(factor) and factor >= 1.0):
        raise ValueError(f"fine_rows must be (r0, r1) and fine_factor >= 1, got {fine_rows}, "
                         f"{factor}")  # fmt: skip
    r0, r1 = max(int(fine_rows[0]), 0), min(int(fine_rows[1]), h)
    return (r0, r1) if r1 - r0 >= 2 else None
