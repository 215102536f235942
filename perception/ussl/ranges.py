"""USSL compared at the ranges things were seen at (§9.5, beyond the source).

A terrain's look drifts with the range it is seen from (the far ground's blur and haze)
about as far as it drifts between terrains, so a label seen near the robot and ground
seen only far away can look alike on their mean features although they are two terrains.
Given every pixel's range bin (:class:`perception.ussl.StreamFitter`'s ``bins``), each
local model keeps its features per bin (:func:`range_sums`); groups of local models are
compared only at the bins both were seen at (:func:`range_matched`), and a superpixel is
labelled only by a label seen at its range (:func:`allowed_at_range`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["RANGE_MIN_PIXELS", "allowed_at_range", "fold_targets", "group_ranges",
           "range_matched", "range_sums", "superpixel_bins"]  # fmt: skip

RANGE_MIN_PIXELS = 50
"""Pixels two groups both need in a range bin for that bin to count in their range-matched
distance (:func:`range_matched`)."""


def range_matched(
    means: np.ndarray,
    counts: np.ndarray,
    pair_distance,
    min_pixels: int = RANGE_MIN_PIXELS,
    others: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Distances ``[n, k]`` of groups compared only at the ranges both were seen at.

    Group ``p`` has ``counts[p, b]`` pixels in range bin ``b`` and the mean feature
    ``means[p, b]`` of those pixels; ``D[p, q] = sum_b w_pqb d_b(p, q) / sum_b w_pqb`` with
    ``d_b`` the ``pair_distance`` of the two groups' means in bin ``b`` and ``w_pqb =
    min(counts[p, b], counts[q, b])`` over the bins where both have at least
    ``min_pixels`` pixels. Two groups with no such bin were never seen at the same range:
    their distance is ``inf`` (not comparable), so a label seen only near the robot cannot
    absorb a group seen only far away on a look that drifts with range.

    Args:
        means: ``[n, B, F]`` mean features per group and bin.
        counts: ``[n, B]`` pixels per group and bin.
        pair_distance: ``(a [n, F], b [k, F]) -> [n, k]`` distances.
        min_pixels: Pixels both groups need in a bin.
        others: Optional ``(means [k, B, F], counts [k, B])`` to compare with (default: the
            groups themselves).

    Returns:
        ``[n, k]`` non-negative distances, ``inf`` where no bin is shared.
    """
    m, c = np.asarray(means, dtype=float), np.asarray(counts, dtype=float)
    m2, c2 = (
        (m, c) if others is None else (np.asarray(others[0], float), np.asarray(others[1], float))
    )
    if m.ndim != 3 or c.shape != m.shape[:2] or m2.ndim != 3 or c2.shape != m2.shape[:2]:
        raise ValueError(f"means [n, B, F] and counts [n, B] must match: {m.shape}, {c.shape}")
    if m2.shape[1:] != m.shape[1:]:
        raise ValueError(f"the two sides' bins and features differ: {m.shape}, {m2.shape}")
    num = np.zeros((m.shape[0], m2.shape[0]))
    den = np.zeros_like(num)
    for b in range(m.shape[1]):
        i, j = np.flatnonzero(c[:, b] >= min_pixels), np.flatnonzero(c2[:, b] >= min_pixels)
        if i.size == 0 or j.size == 0:
            continue
        w = np.minimum(c[i, b][:, None], c2[j, b][None])
        num[np.ix_(i, j)] += w * np.asarray(pair_distance(m[i, b], m2[j, b]), dtype=float)
        den[np.ix_(i, j)] += w
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.inf)


def group_ranges(by_range, comp: np.ndarray, n: int):
    """Per component ``(means [n, B, F], counts [n, B])`` from the local models' ``(sums
    [Q, B, F], counts [Q, B])``."""
    sums, cnt = (np.asarray(x, dtype=float) for x in by_range)
    if sums.ndim != 3 or cnt.shape != sums.shape[:2] or cnt.shape[0] != comp.size:
        raise ValueError(
            f"by_range must be (sums [Q={comp.size}, B, F], counts [Q, B]): {sums.shape}, "
            f"{cnt.shape}"
        )
    gs = np.zeros((n,) + sums.shape[1:])
    gc = np.zeros((n, cnt.shape[1]))
    np.add.at(gs, comp, sums)
    np.add.at(gc, comp, cnt)
    return np.divide(gs, gc[..., None], out=np.zeros_like(gs), where=gc[..., None] > 0), gc


def range_sums(
    frames, node_model: np.ndarray, offsets, bins: np.ndarray, n_models: int, n_bins: int
):
    """Feature sums ``[m, B, F]`` and pixels ``[m, B]`` of a window's local models per range
    bin.

    Args:
        frames: The window's :class:`~perception.ussl.superpixels.FrameSuperpixels`.
        node_model: ``[n]`` local model (0 .. m - 1) of each of the window's nodes.
        offsets: ``[len(frames) + 1]`` first node of each frame.
        bins: ``[h, w]`` int range bin ``0 .. B - 1`` of every pixel.
        n_models: ``m``.
        n_bins: ``B``.
    """
    nb = int(n_bins)
    dim = frames[0].features.shape[1]
    sums, cnt = np.zeros((n_models, nb, dim)), np.zeros((n_models, nb))
    for i, fr in enumerate(frames):
        h = _pixels_per_bin(fr.segments, bins, fr.n, nb).astype(float)
        own = node_model[offsets[i] : offsets[i + 1]]
        np.add.at(cnt, own, h)
        np.add.at(sums, own, h[:, :, None] * fr.features[:, None, :])
    return sums, cnt


def superpixel_bins(segments: np.ndarray, bins: np.ndarray, n: int, n_bins: int) -> np.ndarray:
    """``[n]`` range bin holding most of each superpixel's pixels (``segments`` and ``bins``
    ``[h, w]``; ties to the lower bin)."""
    return np.argmax(_pixels_per_bin(segments, bins, n, n_bins), axis=1)


def _pixels_per_bin(segments: np.ndarray, bins: np.ndarray, n: int, n_bins: int) -> np.ndarray:
    """``[n, n_bins]`` pixels of each of a frame's ``n`` superpixels in each range bin."""
    if segments.shape != bins.shape:
        raise ValueError(f"range bins are {bins.shape}, the frame {segments.shape}")
    key = segments.ravel().astype(np.int64) * int(n_bins) + bins.ravel()
    return np.bincount(key, minlength=int(n) * int(n_bins)).reshape(int(n), int(n_bins))


def allowed_at_range(
    sp_bins: np.ndarray, label_counts: np.ndarray, min_pixels: int = RANGE_MIN_PIXELS
) -> np.ndarray:
    """``[n, L]`` bool: label ``l`` may take superpixel ``i`` when it has at least
    ``min_pixels`` pixels in the superpixel's range bin ``sp_bins[i]`` (``label_counts [L,
    B]``); a superpixel at a range no label was seen at may take any label."""
    ok = np.asarray(label_counts)[:, np.asarray(sp_bins)].T >= min_pixels
    ok[~ok.any(axis=1)] = True
    return ok


def fold_targets(extractor, feat, big, comp, by_range, plain, gate: bool = True) -> np.ndarray:
    """Index among the big components (``big [n_c]`` bool) of the one each component
    ``[n_c]`` folds into: the nearest comparable at the ranges both were seen at
    (:func:`range_matched` under the extractor's distance, from the local models'
    ``by_range``), else ``plain`` (the nearest by mean features); ``plain`` when
    ``by_range`` is None. Without ``gate`` a pair never seen at one range is compared on
    its mean features."""
    if by_range is None:
        return plain
    from perception.ussl.features import feature_distance

    means, counts = group_ranges(by_range, comp, feat.shape[0])
    d = range_matched(
        means, counts, lambda a, b: feature_distance(extractor, a[:, None], b[None]),
        others=(means[big], counts[big]),
    )  # fmt: skip
    if not gate:
        d = np.where(np.isfinite(d), d, feature_distance(extractor, feat[:, None], feat[big][None]))
    return np.where(np.isfinite(d).any(axis=1), np.argmin(d, axis=1), plain)
