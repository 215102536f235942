"""Splitting a label by place on the map, before refinement (an option, off by default).

A USSL label that fuses a never-driven terrain with a little of the driven ground under the
route carries a trace of demonstration evidence for its whole map mass; refinement sees only
the label's totals and maps all of it. :func:`split_by_place` cuts such a label in two where
its part near the route is a small share of its own mass: the part near the route keeps the
label (and all of its evidence, since evidence is read on the route's cells only), the rest
becomes a new label with no evidence, which refinement then adopts or leaves unknown.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import ndimage

from perception.evidence import check_label_grids


def route_mask(demonstrations: Sequence[np.ndarray], shape: tuple[int, int]) -> np.ndarray:
    """``[rows, cols]`` bool: the cells any demonstration visits (``(row, col)`` int rows);
    cells off the grid are ignored."""
    rows, cols = int(shape[0]), int(shape[1])
    if rows < 1 or cols < 1:
        raise ValueError(f"shape must be positive, got {shape}")
    mask = np.zeros((rows, cols), bool)
    for d in demonstrations:
        d = np.asarray(d)
        if d.size == 0:
            continue
        if d.ndim != 2 or d.shape[1] != 2:
            raise ValueError(f"a demonstration must be [T, 2] (row, col), got shape {d.shape}")
        r, c = d[:, 0].astype(int), d[:, 1].astype(int)
        ok = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
        mask[r[ok], c[ok]] = True
    return mask


def _check(shares, route, max_route_share, radius, min_share) -> tuple[np.ndarray, np.ndarray]:
    s = check_label_grids(shares, "shares")
    r = np.asarray(route)
    if r.shape != s.shape[1:] or r.dtype != bool:
        raise ValueError(
            f"route must be a bool [rows, cols] {s.shape[1:]}, got {r.dtype} {r.shape}"
        )
    if not 0.0 < float(max_route_share) < 1.0:
        raise ValueError(f"max_route_share must lie in (0, 1), got {max_route_share}")
    if int(radius) != radius or radius < 0:
        raise ValueError(f"radius must be a non-negative integer, got {radius}")
    if min_share is not None and not 0.0 <= float(min_share) <= 1.0:
        raise ValueError(f"min_share must lie in [0, 1] or be None, got {min_share}")
    return s, r


def near_region(label: np.ndarray, band: np.ndarray, min_share: float | None) -> np.ndarray:
    """``[rows, cols]`` bool: ``band`` and, with ``min_share``, every 8-connected component
    of the label's cells holding at least ``min_share`` that touches ``band``."""
    if min_share is None:
        return band.copy()
    comps, n = ndimage.label(label >= min_share, structure=np.ones((3, 3), bool))
    touch = np.unique(comps[band & (comps > 0)])
    return band | np.isin(comps, touch[touch > 0])


def split_by_place(
    shares,
    route,
    max_route_share: float = 0.1,
    radius: int = 1,
    min_share: float | None = None,
    eligible=None,
) -> tuple[np.ndarray, np.ndarray]:
    """Split every label whose mass near the route is a small minority of its own.

    Args:
        shares: ``[M, rows, cols]`` non-negative label shares on the map.
        route: ``[rows, cols]`` bool, the demonstrations' cells (:func:`route_mask`).
        max_route_share: A label is split when its mass within ``radius`` cells (Chebyshev)
            of the route is above 0 and below this share of its total.
        radius: How far from the route a cell counts as near it.
        min_share: None: the near part is the band around the route. A share: the near part
            also takes the label's connected cells (share >= ``min_share``) that touch the
            band, so only a spatially separate part is split off.
        eligible: Optional ``[M]`` bool: only these labels may be split (for example the
            labels with less than ``min_evidence`` states of evidence).

    Returns:
        ``(new shares [M + n, rows, cols], parent [M + n] int)``: labels ``0..M-1`` keep
        their index (their near part where split), each split-off part is appended with
        its parent's index. With nothing to split the shares come back as they were.
    """
    s, r = _check(shares, route, max_route_share, radius, min_share)
    ok = np.ones(s.shape[0], bool) if eligible is None else np.asarray(eligible)
    if ok.shape != (s.shape[0],) or ok.dtype != bool:
        raise ValueError(f"eligible must be a bool [{s.shape[0]}], got {ok.dtype} {ok.shape}")
    size = 2 * int(radius) + 1
    band = ndimage.binary_dilation(r, structure=np.ones((size, size), bool)) if radius else r
    out, extra, parent = s.copy(), [], list(range(s.shape[0]))
    for m in range(s.shape[0]):
        total = s[m].sum()
        on = s[m][band].sum()
        if not ok[m] or total <= 0 or on <= 0 or on >= max_route_share * total:
            continue
        far = ~near_region(s[m], band, min_share)
        if not np.any(s[m][far] > 0):
            continue
        extra.append(np.where(far, s[m], 0.0))
        out[m] = np.where(far, 0.0, s[m])
        parent.append(m)
    if extra:
        out = np.concatenate([out, np.stack(extra)])
    return out, np.asarray(parent, int)
