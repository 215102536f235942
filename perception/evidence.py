"""Traversal evidence from demonstrations (§9.1, 9.2 step 1, equation (4.1)).

A demonstration is a trajectory of map cells (or of robot poses, converted to cells) that
traverses one known terrain. The traversal evidence of label ``m`` for terrain ``j`` is the
number of trajectory states of terrain ``j``'s demonstrations whose cell holds label ``m``
(4.1). With a binary occupancy grid (:func:`label_occupancy`) this is
exactly that count; with fractional occupancy (:func:`label_shares`) each
state counts by the share of its cell that the label holds.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from perception.camera import MapGrid

__all__ = [
    "label_colocation",
    "label_occupancy",
    "label_shares",
    "poses_to_cells",
    "traversal_evidence",
]


def check_label_grids(label_grids, name: str = "label_grids") -> np.ndarray:
    """``[M, rows, cols]`` per-label occupancy or shares as float, checked: rank 3, finite,
    non-negative (shared by the functions that read label grids).

    Raises:
        ValueError: naming ``name``.
    """
    g = np.asarray(label_grids)
    if g.ndim != 3:
        raise ValueError(f"{name} must be [M, rows, cols], got shape {g.shape}")
    g = g.astype(float)
    if not np.all(np.isfinite(g)) or np.any(g < 0):
        raise ValueError(f"{name} must be finite and non-negative")
    return g


def poses_to_cells(poses: np.ndarray, grid: MapGrid, dedupe: bool = True) -> np.ndarray:
    """Convert a pose track in metres to grid cells.

    Args:
        poses: ``[T, 2]`` positions or ``[T, 3]`` poses ``(x, y, yaw)`` in the map frame.
        grid: The map grid.
        dedupe: Drop consecutive repeats of the same cell.

    Returns:
        ``[T', 2]`` int64 ``(row, col)`` cells.

    Raises:
        ValueError: On a malformed or non-finite track, or a pose off the map.
    """
    p = np.asarray(poses, dtype=float)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f"poses must be [T, 2] or [T, 3], got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("poses must be finite")
    row, col, inside = grid.world_to_cell(p[:, :2])
    if not np.all(inside):
        bad = int(np.flatnonzero(~inside)[0])
        x, y = (float(v) for v in p[bad, :2])
        x1 = grid.origin_x + grid.cols * grid.resolution
        y1 = grid.origin_y + grid.rows * grid.resolution
        raise ValueError(
            f"pose {bad} at ({x:.2f}, {y:.2f}) m is off the map (x {grid.origin_x:g}..{x1:g} m, "
            f"y {grid.origin_y:g}..{y1:g} m)"
        )
    cells = np.stack([row, col], axis=-1)
    if dedupe and len(cells) > 1:
        keep = np.ones(len(cells), dtype=bool)
        keep[1:] = np.any(cells[1:] != cells[:-1], axis=1)
        cells = cells[keep]
    return cells


def _check_cells(cells: np.ndarray, shape: tuple[int, int], i: int) -> np.ndarray:
    c = np.asarray(cells)
    if c.ndim != 2 or c.shape[1] != 2:
        raise ValueError(f"demonstration {i} must be [T, 2] (row, col) cells, got {c.shape}")
    if not np.issubdtype(c.dtype, np.integer):
        raise ValueError(f"demonstration {i} cells must be integers, got dtype {c.dtype}")
    if c.size and (c.min() < 0 or np.any(c.max(axis=0) >= np.asarray(shape))):
        raise ValueError(f"demonstration {i} has cells outside the {shape} grid")
    return c.astype(np.int64, copy=False)


def traversal_evidence(
    label_grids: np.ndarray,
    demonstrations: Sequence[np.ndarray],
    terrains: Sequence[int],
    n_terrains: int | None = None,
) -> np.ndarray:
    """Traversal evidence ``evidence_j(m)`` of every label for every terrain (4.1).

    Args:
        label_grids: ``[M, rows, cols]`` per-label occupancy (bool, or non-negative float
            shares) on the map grid.
        demonstrations: Sequence of ``[T_i, 2]`` int ``(row, col)`` cell trajectories.
        terrains: Terrain index of each demonstration, in ``[0, K)``.
        n_terrains: Number of terrains ``K`` (default: ``max(terrains) + 1``). Every terrain
            needs at least one demonstration.

    Returns:
        ``[M, K]`` float evidence: for label ``m`` and terrain ``j``, the sum over all
        states of terrain ``j``'s demonstrations of ``label_grids[m, row, col]``.
    """
    grids = check_label_grids(label_grids)
    terrains = np.asarray(terrains)
    if len(demonstrations) != len(terrains):
        raise ValueError(f"{len(demonstrations)} demonstrations but {len(terrains)} terrains")
    if len(terrains) == 0:
        raise ValueError("at least one demonstration is needed")
    if not np.issubdtype(terrains.dtype, np.integer) or terrains.min() < 0:
        raise ValueError("terrain indices must be non-negative integers")
    k = int(terrains.max()) + 1 if n_terrains is None else int(n_terrains)
    if terrains.max() >= k:
        raise ValueError(f"terrain index {terrains.max()} out of range for n_terrains={k}")
    missing = sorted(set(range(k)) - set(terrains.tolist()))
    if missing:
        raise ValueError(f"terrains {missing} have no demonstration (§9.2 needs one each)")
    out = np.zeros((grids.shape[0], k))
    for i, (cells, j) in enumerate(zip(demonstrations, terrains, strict=True)):
        c = _check_cells(cells, grids.shape[1:], i)
        out[:, int(j)] += grids[:, c[:, 0], c[:, 1]].sum(axis=1)
    return out


def label_occupancy(counts: np.ndarray, min_hits: int = 1) -> np.ndarray:
    """Binary per-label occupancy: a cell holds label ``m`` when it has ``min_hits`` hits.

    Args:
        counts: ``[M, rows, cols]`` hit counts from :func:`project_labels`.
        min_hits: Minimum number of hits (>= 1).

    Returns:
        ``[M, rows, cols]`` bool.
    """
    if int(min_hits) < 1:
        raise ValueError(f"min_hits must be >= 1, got {min_hits}")
    counts = np.asarray(counts)
    if counts.ndim != 3:
        raise ValueError(f"counts must be [M, rows, cols], got shape {counts.shape}")
    return counts >= int(min_hits)


def label_shares(counts: np.ndarray) -> np.ndarray:
    """Fractional per-label occupancy: each cell's share of hits per label.

    Args:
        counts: ``[M, rows, cols]`` hit counts.

    Returns:
        ``[M, rows, cols]`` float; shares sum to 1 over labels in every cell with hits and
        are 0 in cells without any.
    """
    counts = np.asarray(counts, dtype=float)
    if counts.ndim != 3:
        raise ValueError(f"counts must be [M, rows, cols], got shape {counts.shape}")
    if np.any(counts < 0) or not np.all(np.isfinite(counts)):
        raise ValueError("counts must be finite and non-negative")
    total = counts.sum(axis=0, keepdims=True)
    return np.divide(counts, total, out=np.zeros_like(counts), where=total > 0)


def label_colocation(label_grids: np.ndarray) -> np.ndarray:
    """How much ground each pair of labels shares on the map.

    ``C[m, n] = sum_c g_m(c) g_n(c)`` over the cells ``c`` (with
    :func:`label_shares` input: the expected number of cells where a hit of ``m`` and a
    hit of ``n`` fall together). A label seen from far away shares the cells of the labels
    the same ground gets from close by; a band seen only beside the route shares cells
    with the labels beside it only along its border.

    Args:
        label_grids: ``[M, rows, cols]`` non-negative per-label occupancy or shares.

    Returns:
        ``[M, M]`` symmetric float co-location matrix.
    """
    g = check_label_grids(label_grids)
    flat = g.reshape(g.shape[0], -1)
    return flat @ flat.T
