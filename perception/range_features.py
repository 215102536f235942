"""Label appearance by range: compare a label with a terrain at the range both were seen at.

A terrain's look drifts with the range it is seen from (the far band's footprint blur and
haze narrow its histograms and wash out its texture) about as far as it drifts between
terrains, so a label seen only far away compares badly with a terrain prototype made of
labels seen near the robot. :class:`RangeFeatures` keeps, per label, the mean feature
vector of its ground pixels in range bins (each pixel carries the features of the
superpixel that labelled it); :func:`prototype_distance` compares a label with a terrain
prototype bin by bin (the label's mean features at a range against the prototype's at the
same range, or the nearest range the prototype's labels were seen at), weighted by the
label's pixels per bin. :func:`perception.refine.refine_labels` uses it for step 7.
:func:`prototype_match` measures that distance against the prototype's own labels' spread
at the same range (step 7's range-matched test).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["MIN_PIXELS", "RangeFeatures", "prototype_distance", "prototype_match", "range_bins"]

MIN_PIXELS = 50
"""Pixels a label needs in a range bin to count in a prototype there."""


def range_bins(rays, edges) -> np.ndarray:
    """``[h, w]`` range bin of every pixel's ground point (``searchsorted(edges, r)``,
    ``r`` the horizontal distance from the camera), -1 for pixels off the ground."""
    e = np.asarray(edges, dtype=float)
    if e.ndim != 1 or e.size == 0 or not np.all(np.isfinite(e)) or np.any(np.diff(e) <= 0):
        raise ValueError(f"range edges must be increasing finite metres, got {edges}")
    c = rays.camera.position
    r = np.hypot(rays.points[..., 0] - c[0], rays.points[..., 1] - c[1])
    return np.where(rays.valid, np.searchsorted(e, np.nan_to_num(r, nan=np.inf)), -1)


@dataclass(eq=False)
class RangeFeatures:
    """Per label and range bin: the sum of its ground pixels' feature vectors and their
    count (``sums [M, B, F]``, ``counts [M, B]``, ``B = len(edges) + 1``)."""

    edges: tuple[float, ...]
    sums: np.ndarray
    counts: np.ndarray

    @classmethod
    def empty(cls, n_labels: int, dim: int, edges) -> RangeFeatures:
        nb = len(edges) + 1
        return cls(tuple(float(x) for x in edges), np.zeros((n_labels, nb, dim)),
                   np.zeros((n_labels, nb)))  # fmt: skip

    def add(self, labels: np.ndarray, segments: np.ndarray, features: np.ndarray, bins) -> None:
        """Add one frame: ``labels`` and ``segments`` ``[h, w]`` (the superpixel that labelled
        each pixel), the superpixels' ``features [S, F]``, ``bins [h, w]`` (:func:`range_bins`)."""
        m_l, nb = self.counts.shape
        ok = (bins >= 0) & (labels >= 0)
        n_s = features.shape[0]
        key = (segments[ok] * m_l + labels[ok]) * nb + bins[ok]
        h = np.bincount(key, minlength=n_s * m_l * nb).reshape(n_s, m_l, nb).astype(float)
        self.sums += np.einsum("smb,sf->mbf", h, features)
        self.counts += h.sum(axis=0)

    def means(self) -> np.ndarray:
        """``[M, B, F]`` mean feature vectors (0 where a label has no pixel in a bin)."""
        c = self.counts[..., None]
        return np.divide(self.sums, c, out=np.zeros_like(self.sums), where=c > 0)


def prototype_distance(rf: RangeFeatures, distance, features, min_pixels: int = MIN_PIXELS):
    """``d(weights [J, M]) -> [M, J]``: every label's distance to each prototype whose
    weights over the labels are ``weights[j]``, compared range bin by range bin.

    The prototype's features in bin ``b`` are the weighted mean of its labels' mean
    features there (labels with at least ``min_pixels`` pixels in the bin); a label's
    distance is the pixel-weighted mean over its bins of ``distance`` to the prototype's
    features in that bin, or in the nearest bin it has. A label without ground pixels, or
    a prototype with none, falls back to ``distance`` of the plain ``features`` [M, F]."""
    mean, cnt = rf.means(), rf.counts
    f = np.asarray(features, dtype=float)
    ok = cnt >= min_pixels
    nb = cnt.shape[1]

    def dist(weights: np.ndarray) -> np.ndarray:
        w = np.asarray(weights, dtype=float)
        plain = np.asarray(distance(f[:, None, :], (w @ f)[None]), dtype=float)
        out = plain.copy()
        seen = cnt.sum(axis=1) > 0
        for j in range(w.shape[0]):
            ww = w[j][:, None] * ok
            den = ww.sum(axis=0)
            idx = np.flatnonzero(den > 0)
            if idx.size == 0:
                continue
            proto = np.einsum("mb,mbf->bf", ww, mean) / np.where(den > 0, den, 1.0)[:, None]
            near = idx[np.abs(np.arange(nb)[:, None] - idx[None]).argmin(axis=1)]
            d = np.asarray(distance(mean, proto[near][None]), dtype=float)  # [M, B]
            tot = np.maximum(cnt.sum(axis=1), 1e-12)
            out[seen, j] = ((cnt * d).sum(axis=1) / tot)[seen]
        return out

    return dist


def prototype_match(rf: RangeFeatures, distance, min_pixels: int = MIN_PIXELS, min_labels: int = 2):
    """``r(weights [J, M]) -> [M, J]``: how far every label lies from each prototype,
    compared at the ranges both were seen at, in units of the prototype's own labels'
    spread there.

    The members of prototype ``j`` are the labels with ``weights[j] > 0``. In range bin
    ``b``, its members with at least ``min_pixels`` pixels there give its features
    ``p_jb`` (their weighted mean features, as in :func:`prototype_distance`) and its
    spread ``s_jb``, the largest ``distance`` of one of them to ``p_jb``; a bin with
    fewer than ``min_labels`` (>= 2) such members, or no spread, says nothing. Label ``m``'s
    ratio is the mean of ``distance(mean_mb, p_jb) / s_jb`` over the bins where it has
    ``min_pixels`` pixels and ``j`` says something, weighted by its pixels there; NaN
    where there is no such bin (never seen at a range the prototype's labels were).
    A ratio above 1 puts the label farther from the terrain than any of its own labels
    at the same range."""
    if int(min_labels) < 2 or int(min_pixels) < 1:
        raise ValueError(
            f"min_labels must be >= 2 (one label has no spread) and min_pixels >= 1, got "
            f"{min_labels}, {min_pixels}"
        )
    mean, cnt = rf.means(), rf.counts
    ok = cnt >= min_pixels

    def ratio(weights: np.ndarray) -> np.ndarray:
        w = np.asarray(weights, dtype=float)
        if w.ndim != 2 or w.shape[1] != cnt.shape[0] or np.any(w < 0):
            raise ValueError(f"weights must be non-negative [J, M={cnt.shape[0]}], got {w.shape}")
        num, den = np.zeros((cnt.shape[0], w.shape[0])), np.zeros((cnt.shape[0], w.shape[0]))
        for j in range(w.shape[0]):
            for b in range(cnt.shape[1]):
                mem = np.flatnonzero((w[j] > 0) & ok[:, b])
                if mem.size < int(min_labels):
                    continue
                p = (w[j, mem, None] * mean[mem, b]).sum(axis=0) / w[j, mem].sum()
                d = np.asarray(distance(mean[:, b], p[None]), dtype=float)  # [M]
                spread = float(d[mem].max())
                if not spread > 0:
                    continue
                px = np.where(ok[:, b], cnt[:, b], 0.0)
                num[:, j] += px * d / spread
                den[:, j] += px
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)

    return ratio
