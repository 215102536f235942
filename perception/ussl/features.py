"""Superpixel features of USSL (§9.5): the extractor protocol and the colour/texture default.

See :mod:`perception.ussl` for the method.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from skimage.color import rgb2lab
from skimage.feature import local_binary_pattern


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
