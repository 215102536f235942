"""Superpixel features of USSL (§9.5): the extractor protocol and the colour/texture default.

See :mod:`perception.ussl` for the method.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from skimage.color import rgb2lab
from skimage.feature import local_binary_pattern


def _lab_means(image: np.ndarray, segments: np.ndarray, n: int):
    """``(lab [h, w, 3], seg [h*w], size [n], mean [n, 3])``: the image in CIELAB, the flat
    superpixel ids, each superpixel's pixel count (at least 1) and its mean Lab colour."""
    lab = rgb2lab(image)
    seg = segments.ravel()
    size = np.maximum(np.bincount(seg, minlength=n), 1)
    mean = np.stack(
        [np.bincount(seg, lab[..., c].ravel(), minlength=n) / size for c in range(3)], axis=1
    )
    return lab, seg, size, mean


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


def feature_distance(extractor, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``d(a, b)`` along the last axis (broadcasting) of an extractor's features: its own
    ``distance`` method when it has one, else the Euclidean norm (4.14)."""
    dist = getattr(extractor, "distance", None)
    if dist is not None:
        return dist(a, b)
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    return np.sqrt((d * d).sum(axis=-1))


def chi_square(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Chi-square distance ``0.5 * sum_k (p_k - q_k)^2 / (p_k + q_k)`` of histograms along
    the last axis (broadcasting; bins empty in both count 0). In ``[0, 1]`` for normalised
    histograms: 0 for equal ones, 1 for disjoint ones."""
    p, q = np.asarray(p, dtype=float), np.asarray(q, dtype=float)
    s = p + q
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.where(s > 0, (p - q) ** 2 / np.where(s > 0, s, 1.0), 0.0)
    return 0.5 * r.sum(axis=-1)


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

    def blocks(self) -> tuple[tuple[int, int], ...]:
        """``(start, stop)`` columns of the five blocks: mean colour, the L, a and b
        histograms, the LBP histogram."""
        nb, p2 = int(self.hist_bins), int(self.lbp_points) + 2
        cut = np.cumsum([0, 3, nb, nb, nb, p2])
        return tuple((int(a), int(b)) for a, b in zip(cut[:-1], cut[1:], strict=True))

    def __call__(self, image: np.ndarray, segments: np.ndarray, n_segments: int) -> np.ndarray:
        """Features ``[n_segments, F]`` of the superpixels ``segments [h, w]`` of ``image``."""
        n = int(n_segments)
        lab, seg, size, mean = _lab_means(image, segments, n)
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


def _soft_hist(segments: np.ndarray, x: np.ndarray, n_seg: int, n_bins: int) -> np.ndarray:
    """Normalised histogram ``[n_seg, n_bins]`` per segment of values ``x`` in bin units
    ``[0, n_bins)``, each value split linearly between its two nearest bin centres."""
    c = np.clip(np.asarray(x, dtype=float).ravel() - 0.5, 0.0, n_bins - 1.0)
    lo = np.floor(c).astype(np.int64)
    hi = np.minimum(lo + 1, n_bins - 1)
    w_hi = c - lo
    seg = segments.ravel().astype(np.int64) * n_bins
    h = np.bincount(seg + lo, 1.0 - w_hi, minlength=n_seg * n_bins)
    h += np.bincount(seg + hi, w_hi, minlength=n_seg * n_bins)
    h = h.reshape(n_seg, n_bins)
    return h / np.maximum(h.sum(axis=1, keepdims=True), 1e-12)


def _check_texture(scales, n_scales: int, bins: int, points: int, radii, smooth) -> None:
    """ValueError unless the block scales, histogram bins, LBP points, radii and
    smoothing of a block extractor are valid."""
    if len(scales) != n_scales or not all(np.isfinite(s) and s > 0 for s in scales):
        raise ValueError(f"scales must be {n_scales} positive numbers, got {scales}")
    if int(bins) < 2:
        raise ValueError(f"histogram bins must be >= 2, got {bins}")
    if int(points) < 4:
        raise ValueError(f"lbp_points must be >= 4, got {points}")
    if not radii or not all(r > 0 for r in radii):
        raise ValueError(f"lbp_radii must be positive, got {radii}")
    if not smooth >= 0:
        raise ValueError(f"smooth must be >= 0, got {smooth}")


def _lbp_hists(lightness, segments, n: int, points: int, radii, smooth: float) -> list:
    """Normalised uniform-LBP histograms ``[n, points + 2]`` per segment, one per radius,
    of ``lightness`` (CIE L) smoothed by a Gaussian of ``smooth`` pixels."""
    from scipy.ndimage import gaussian_filter

    light = np.asarray(lightness, dtype=float) * 2.55
    if smooth:
        light = gaussian_filter(light, float(smooth))
    gray = np.clip(light, 0, 255).astype(np.uint8)
    p = int(points)
    return [
        _segment_hist(
            segments, local_binary_pattern(gray, p, float(r), method="uniform").astype(np.int64),
            n, p + 2,
        )
        for r in radii
    ]  # fmt: skip


@dataclass(frozen=True)
class BlockFeatures:
    """Mean Lab colour, fine Lab histograms and multi-scale LBP, compared block by block.

    The feature vector of a superpixel holds three blocks:

    * mean colour ``(L, a, b)`` in CIE Lab, ``[3]``;
    * colour: normalised histograms of L over ``[0, 100]`` and of a and b over
      ``[-lab_range, lab_range]`` (clipped), ``colour_bins`` bins each, every pixel split
      linearly between its two nearest bins, ``[3 * colour_bins]``;
    * texture: the rotation-invariant uniform LBP histograms of the lightness, smoothed by a
      Gaussian of ``smooth`` pixels, with ``lbp_points`` neighbours at each radius of
      ``lbp_radii``, ``[len(lbp_radii) * (lbp_points + 2)]``.

    :meth:`distance` puts every block on its own scale and averages them:

    ``d = [(1 - exp(-dE / tau)) / u_1 + mean_c chi2(h_c) / u_2 + mean_r chi2(lbp_r) / u_3] / 3``

    with ``u`` = :attr:`scales`, the blocks' typical distance between adjacent superpixels
    (:meth:`calibrate`)``

    with ``Delta E`` the Euclidean distance of the mean colours (CIE76), ``tau`` =
    ``colour_scale``, and the chi-square distances (:func:`chi_square`) averaged over the
    colour channels and over the LBP radii. No block can drown another, however many bins it
    has. Similarity is ``1 / (1 + d)`` (4.14).

    Attributes:
        colour_bins: Bins per Lab channel (>= 2).
        lab_range: Half-range of the a and b histograms.
        lbp_points: LBP neighbours ``P`` (>= 4).
        lbp_radii: LBP radii (> 0), one histogram each.
        smooth: Gaussian smoothing (pixels) of the lightness before the LBP (0: none).
        colour_scale: ``tau`` (Delta E units) of the mean-colour block.
        scales: The unit of each block's distance (mean colour, colour, texture):
            :meth:`calibrate` sets them to the median block distance between adjacent
            superpixels of the stream, so that each block is compared on its own scale.
    """

    colour_bins: int = 16
    lab_range: float = 50.0
    lbp_points: int = 8
    lbp_radii: tuple[float, ...] = (1.0, 3.0)
    smooth: float = 1.0
    colour_scale: float = 10.0
    scales: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        _check_texture(self.scales, 3, self.colour_bins, self.lbp_points, self.lbp_radii,
                       self.smooth)  # fmt: skip
        if not (self.lab_range > 0 and self.colour_scale > 0):
            raise ValueError("lab_range and colour_scale must be positive")

    def _sizes(self) -> tuple[int, int, int]:
        nb = int(self.colour_bins)
        return 3, 3 * nb, len(self.lbp_radii) * (int(self.lbp_points) + 2)

    @property
    def dim(self) -> int:
        """Feature length ``F = 3 + 3 * colour_bins + len(lbp_radii) * (lbp_points + 2)``."""
        return sum(self._sizes())

    def __call__(self, image: np.ndarray, segments: np.ndarray, n_segments: int) -> np.ndarray:
        """Features ``[n_segments, F]`` of the superpixels ``segments [h, w]`` of ``image``."""
        n = int(n_segments)
        lab, seg, size, mean = _lab_means(image, segments, n)
        nb = int(self.colour_bins)
        lo = np.array([0.0, -self.lab_range, -self.lab_range])
        hi = np.array([100.0, self.lab_range, self.lab_range])
        q = (lab - lo) / (hi - lo) * nb
        hists = [_soft_hist(segments, q[..., c], n, nb) for c in range(3)]
        hists += _lbp_hists(lab[..., 0], segments, n, self.lbp_points, self.lbp_radii, self.smooth)
        return np.concatenate([mean] + hists, axis=1)

    def block_distances(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """``[..., 3]`` unscaled distances of the three blocks, each in ``[0, 1]``: ``1 -
        exp(-dE / tau)``, the mean chi-square over L, a, b and over the LBP radii."""
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        nb, p2 = int(self.colour_bins), int(self.lbp_points) + 2
        de = np.sqrt(((a[..., :3] - b[..., :3]) ** 2).sum(axis=-1))
        col = [slice(3 + k * nb, 3 + (k + 1) * nb) for k in range(3)]
        o = 3 + 3 * nb
        tex = [slice(o + k * p2, o + (k + 1) * p2) for k in range(len(self.lbp_radii))]
        return np.stack(
            [
                1.0 - np.exp(-de / float(self.colour_scale)),
                sum(chi_square(a[..., s], b[..., s]) for s in col) / len(col),
                sum(chi_square(a[..., s], b[..., s]) for s in tex) / len(tex),
            ],
            axis=-1,
        )

    def calibrate(self, features: np.ndarray, edges: np.ndarray) -> BlockFeatures:
        """This extractor with :attr:`scales` set to the median block distances over the
        adjacent pairs ``edges [E, 2]`` of ``features [n, F]`` (unchanged without edges)."""
        from dataclasses import replace

        e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
        if e.shape[0] == 0:
            return self
        d = self.block_distances(features[e[:, 0]], features[e[:, 1]])
        med = np.median(d, axis=0)
        fallback = np.maximum(d.mean(axis=0), 1e-6)
        scales = tuple(
            float(m) if m > 1e-6 else float(f) for m, f in zip(med, fallback, strict=True)
        )
        return replace(self, scales=scales)

    def _bin_weights(self) -> np.ndarray:
        """Weight of each histogram bin in :meth:`distance`: ``1 / 6`` over the colour
        channels, ``1 / (2 * len(lbp_radii))`` over the LBP radii (each chi-square carries
        its own ``1 / 2``), all divided by the 3 blocks."""
        _, nc, nt = self._sizes()
        w_col = np.full(nc, 0.5 / 3.0 / self.scales[1])
        w_tex = np.full(nt, 0.5 / len(self.lbp_radii) / self.scales[2])
        return np.concatenate([w_col, w_tex]) / 3.0

    def distance(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Block distance ``d(a, b) >= 0`` along the last axis (broadcasting)."""
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        de = np.sqrt(((a[..., :3] - b[..., :3]) ** 2).sum(axis=-1))
        d_mean = (1.0 - np.exp(-de / float(self.colour_scale))) / 3.0 / self.scales[0]
        p, q = a[..., 3:], b[..., 3:]
        s = p + q
        s = np.where(s > 0, s, 1.0)
        return d_mean + ((p - q) ** 2 / s) @ self._bin_weights()


def _scaled_distance(a, b, weights: np.ndarray) -> np.ndarray:
    """``sqrt(sum_k w_k (a_k - b_k)^2)`` along the last axis (broadcasting)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return np.sqrt(np.maximum(((a - b) ** 2) @ weights, 0.0))


def _column_weights(blocks, variances) -> np.ndarray:
    """Per-column weights ``sum_{b ∋ k} 1 / (B v_b)`` of the block-scaled distance (0 for a
    column in no block)."""
    w = np.zeros(max(hi for _, hi in blocks))
    for (lo, hi), v in zip(blocks, variances, strict=True):
        w[lo:hi] += 1.0 / (len(blocks) * float(v))
    return w


@dataclass(frozen=True)
class InvariantFeatures:
    """Colour and texture that a change of exposure does not move, compared block by block.

    A change of light that scales the three channels alike (an exposure ramp over a drive,
    a cast shadow, vignetting) moves the CIE Lab mean colour and histograms of a terrain
    as much as a change of terrain does; the chromaticity ``(r, g) = (R, G) / (R + G + B)``
    of the sRGB values does not move (the sRGB curve is close to a power law, so a gain on
    linear light is a common factor of the three encoded values). The feature vector of a
    superpixel holds five blocks:

    * mean lightness ``L / 100`` (CIE Lab), ``[1]``;
    * mean chromaticity ``(r, g)``, ``[2]``;
    * the square root of the normalised histogram of ``L`` over ``[0, 100]``, ``[bins]``;
    * the square roots of the histograms of ``r`` and ``g`` over ``1/3 +- chroma_range``
      (clipped), ``[2 * bins]``;
    * the square roots of the rotation-invariant uniform LBP histograms of the lightness,
      smoothed by a Gaussian of ``smooth`` pixels (sensor noise would make every terrain
      look alike at radius 1), at each radius of ``lbp_radii``, ``[len(lbp_radii) *
      (lbp_points + 2)]``.

    Every histogram pixel is split linearly between its two nearest bins (LBP codes are
    exact). Square roots make the Euclidean distance of two histograms their Hellinger
    distance ``sqrt(sum_k (sqrt(p_k) - sqrt(q_k))^2)``, a histogram distance, and keep the
    size-weighted mean of a cluster a valid point of the same space. :meth:`distance`
    compares each block on its own scale:

    ``d(x, y)^2 = (1 / B) sum_b ||x_b - y_b||^2 / v_b``

    with ``v_b`` = :attr:`scales`; :meth:`calibrate` sets them to the median squared block
    distance between adjacent superpixels (mostly pairs of one terrain), so a block that
    varies much inside a terrain weighs little, whatever its length or units. Similarity is
    ``1 / (1 + d)`` (4.14).

    Attributes:
        bins: Bins of each histogram (>= 2).
        chroma_range: Half-range of the ``r`` and ``g`` histograms around ``1/3``.
        lbp_points: LBP neighbours ``P`` (>= 4).
        lbp_radii: LBP radii (> 0), one histogram each.
        smooth: Gaussian smoothing (pixels) of the lightness before the LBP (0: none).
        scales: ``v_b > 0`` of the five blocks (:meth:`calibrate`).
    """

    bins: int = 16
    chroma_range: float = 0.25
    lbp_points: int = 8
    lbp_radii: tuple[float, ...] = (1.0, 2.0)
    smooth: float = 1.0
    scales: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        _check_texture(self.scales, 5, self.bins, self.lbp_points, self.lbp_radii, self.smooth)
        if not 0 < self.chroma_range <= 1.0 / 3.0:
            raise ValueError(f"chroma_range must be in (0, 1/3], got {self.chroma_range}")
        object.__setattr__(self, "_weights", _column_weights(self.blocks(), self.scales))

    def blocks(self) -> tuple[tuple[int, int], ...]:
        """``(start, stop)`` columns of the five blocks: mean lightness, mean
        chromaticity, the lightness histogram, the chromaticity histograms, the LBP
        histograms."""
        nb = int(self.bins)
        nt = len(self.lbp_radii) * (int(self.lbp_points) + 2)
        cut = np.cumsum([0, 1, 2, nb, 2 * nb, nt])
        return tuple((int(a), int(b)) for a, b in zip(cut[:-1], cut[1:], strict=True))

    @property
    def dim(self) -> int:
        """``F = 3 + 3 * bins + len(lbp_radii) * (lbp_points + 2)``."""
        return self.blocks()[-1][1]

    def __call__(self, image: np.ndarray, segments: np.ndarray, n_segments: int) -> np.ndarray:
        """Features ``[n_segments, F]`` of the superpixels ``segments [h, w]`` of ``image``."""
        n, nb = int(n_segments), int(self.bins)
        lab, seg, size, mean = _lab_means(image, segments, n)
        rgb = np.asarray(image, dtype=float)
        tot = rgb.sum(axis=-1)
        dark = tot <= 0
        safe = np.where(dark, 1.0, tot)[..., None]
        chrom = np.where(dark[..., None], 1.0 / 3.0, rgb[..., :2] / safe)
        mean_rg = np.stack(
            [np.bincount(seg, chrom[..., c].ravel(), minlength=n) / size for c in range(2)], 1
        )
        lo, span = 1.0 / 3.0 - self.chroma_range, 2.0 * self.chroma_range
        hists = [_soft_hist(segments, lab[..., 0] / 100.0 * nb, n, nb)]
        hists += [_soft_hist(segments, (chrom[..., c] - lo) / span * nb, n, nb) for c in range(2)]
        hists += _lbp_hists(lab[..., 0], segments, n, self.lbp_points, self.lbp_radii, self.smooth)
        return np.concatenate([mean[:, :1] / 100.0, mean_rg] + [np.sqrt(h) for h in hists], 1)

    def calibrate(self, features: np.ndarray, edges: np.ndarray) -> InvariantFeatures:
        """This extractor with :attr:`scales` the median squared block distances over the
        adjacent pairs ``edges [E, 2]`` of ``features [n, F]`` (unchanged without edges; a
        block whose median is 0 takes its mean, or 1)."""
        from dataclasses import replace

        e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
        if e.shape[0] == 0:
            return self
        d = features[e[:, 0]] - features[e[:, 1]]
        sq = np.stack([(d[:, lo:hi] ** 2).sum(axis=1) for lo, hi in self.blocks()], axis=1)
        med, avg = np.median(sq, axis=0), sq.mean(axis=0)
        scales = tuple(
            float(m) if m > 1e-12 else (float(a) if a > 1e-12 else 1.0)
            for m, a in zip(med, avg, strict=True)
        )
        return replace(self, scales=scales)

    def distance(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Block-scaled distance ``d(a, b) >= 0`` along the last axis (broadcasting)."""
        return _scaled_distance(a, b, self._weights)


@dataclass(frozen=True)
class BlockScaled:
    """An extractor whose features are compared block by block, each on its own scale.

    ``d(x, y) = sqrt((1 / B) sum_b ||x_b - y_b||^2 / v_b)`` over the ``B`` blocks ``x_b``
    (column ranges) of the feature vector, with ``v_b`` the block's within-label variance
    (:func:`perception.ussl.labels.block_variances`: the mean squared distance of a local
    model from its label's prototype in that block). A member is then at distance about 1
    from its own prototype in every block, whatever the block's length or units, so no
    block drowns another (a 10-bin texture histogram that varies as much inside a terrain
    as between terrains weighs little; a mean colour that is stable inside a terrain
    weighs much). Similarity is ``1 / (1 + d)`` (4.14).

    Attributes:
        base: The extractor that computes the features.
        blocks: ``(start, stop)`` column range of each block.
        variances: ``v_b > 0`` of each block.
    """

    base: FeatureExtractor
    blocks: tuple[tuple[int, int], ...]
    variances: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.blocks) != len(self.variances) or not self.blocks:
            raise ValueError("blocks and variances must be non-empty and of one length")
        if not all(np.isfinite(v) and v > 0 for v in self.variances):
            raise ValueError(f"variances must be positive, got {self.variances}")
        if any(not 0 <= a < b <= self.base.dim for a, b in self.blocks):
            raise ValueError(f"blocks must be column ranges in [0, {self.base.dim}]")
        object.__setattr__(self, "_weights", _column_weights(self.blocks, self.variances))

    @property
    def dim(self) -> int:
        """Feature length of :attr:`base`."""
        return int(self.base.dim)

    def __call__(self, image: np.ndarray, segments: np.ndarray, n_segments: int) -> np.ndarray:
        """The base extractor's features ``[n_segments, F]``."""
        return self.base(image, segments, n_segments)

    def column_weights(self) -> np.ndarray:
        """``[F]`` weights ``s_k`` with ``d(x, y)^2 = sum_k s_k (x_k - y_k)^2`` (0 for a
        column in no block)."""
        w = self._weights
        return np.pad(w, (0, max(self.dim - w.shape[0], 0)))

    def distance(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Block-scaled distance ``d(a, b) >= 0`` along the last axis (broadcasting; columns
        in no block do not count)."""
        w = self._weights
        extra = np.shape(a)[-1] - w.shape[0]
        return _scaled_distance(a, b, np.pad(w, (0, extra)) if extra > 0 else w)
