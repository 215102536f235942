"""Demonstrations: cell sequences on the grid, and pose tracks in metres (§1).

A demonstration is ``xi = [s_1 ... s_T]``, ``T >= 2`` cells ``(row, col)``, from a start (the
first cell) to a goal (the last cell), each step to a neighbour. Whether the steps are moves
of a given grid is checked by :meth:`rabrl_jax.GridMDP.validate`. Grid rows grow with ``y``
and columns with ``x``: cell ``(r, c)`` covers ``x in [x0 + c res, x0 + (c + 1) res)`` and
``y in [y0 + r res, y0 + (r + 1) res)`` for the map origin ``(x0, y0)``.
"""

from __future__ import annotations

import warnings

import numpy as np

from rabrl_jax.engine.validation import check_resolution, integral_cells


class Demonstration:
    """One demonstration: ``cells [T, 2]`` (row, col) integer cells, start first, goal last.

    Raises:
      ValueError: on a wrong shape, non-integer cells, fewer than 2 cells, or a goal that is
        visited before the end.
    """

    __slots__ = ("cells",)

    def __init__(self, cells):
        arr = np.asarray(cells)
        if arr.ndim != 2 or arr.shape[-1] != 2:
            raise ValueError(f"demonstration cells must have shape [T, 2], got {arr.shape}")
        if arr.shape[0] < 2:
            raise ValueError(
                f"a demonstration needs at least 2 cells (start and goal), got {arr.shape[0]}"
            )
        arr = integral_cells(arr, "demonstration cells")
        goal = arr[-1]
        early = np.all(arr[:-1] == goal, axis=1)
        if early.any():
            t = int(np.argmax(early))
            raise ValueError(
                f"the goal {tuple(goal.tolist())} is visited before the end of the demonstration "
                f"(at step {t})"
            )
        arr.setflags(write=False)
        self.cells = arr

    def __len__(self) -> int:
        return self.cells.shape[0]

    @property
    def start(self) -> tuple[int, int]:
        return (int(self.cells[0, 0]), int(self.cells[0, 1]))

    @property
    def goal(self) -> tuple[int, int]:
        return (int(self.cells[-1, 0]), int(self.cells[-1, 1]))

    def __repr__(self) -> str:
        return f"Demonstration(T={len(self)}, start={self.start}, goal={self.goal})"

    def __eq__(self, other) -> bool:
        return isinstance(other, Demonstration) and np.array_equal(self.cells, other.cells)

    def __hash__(self) -> int:
        return hash(self.cells.tobytes())

    @classmethod
    def from_poses(
        cls,
        xy,
        *,
        resolution: float,
        origin=(0.0, 0.0),
        shape=None,
        connectivity: int = 8,
        passable=None,
        warn_gap: int | None = None,
    ) -> Demonstration:
        """Convert a pose track in metres to a demonstration (§1).

        Poses map to cells with the map's resolution and origin; repeated cells are dropped, and
        gaps between non-adjacent consecutive cells are filled along a straight line (a
        Bresenham line for 8-connectivity, a 4-connected staircase for 4-connectivity). Only
        the first two columns (x, y) are used, so ``(x, y, yaw)`` tracks work too. The fill
        follows the straight line only: an obstacle on it is an error, not a silent detour
        (checked here when ``passable`` is given, naming the pose in metres; otherwise later by
        :meth:`GridMDP.validate`, naming the cell).

        Args:
          xy: ``[T, 2+]`` positions in metres.
          resolution: metres per cell.
          origin: ``(x, y)`` of the lower-left corner of cell ``(0, 0)``.
          shape: optional ``(H, W)`` of the map, to reject poses off the map.
          connectivity: 8 or 4.
          passable: optional ``[H, W]`` bool map (implies ``shape``), to reject a pose on an
            obstacle, or a straight fill between two poses through one, naming the pose(s).
          warn_gap: warn (``RuntimeWarning``) when two consecutive poses are more than this
            many moves apart, so that a dropout filled with a straight line is not silent
            (``None``: :data:`GAP_WARN_MOVES`; ``0``: never).

        Raises:
          ValueError: on bad shapes, NaN poses, a pose off the map or on an obstacle (with its
            index and position), or a track that stays in one cell.
        """
        p = np.asarray(xy, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] < 2:
            raise ValueError(f"poses must have shape [T, 2] (x, y) or [T, 3], got {p.shape}")
        if not np.all(np.isfinite(p[:, :2])):
            raise ValueError("poses contain NaN or inf")
        res = check_resolution(resolution)
        if connectivity not in (4, 8):
            raise ValueError(f"connectivity must be 4 or 8, got {connectivity!r}")
        x0, y0 = (float(v) for v in origin)
        if passable is not None:
            passable = np.asarray(passable, bool)
            if passable.ndim != 2:
                raise ValueError(f"passable must have shape [H, W], got {passable.shape}")
            if shape is not None and tuple(shape) != passable.shape:
                raise ValueError(f"shape {tuple(shape)} differs from passable {passable.shape}")
            shape = passable.shape
        cols = np.floor((p[:, 0] - x0) / res).astype(np.int64)
        rows = np.floor((p[:, 1] - y0) / res).astype(np.int64)
        if shape is not None:
            H, W = shape
            off = (rows < 0) | (rows >= H) | (cols < 0) | (cols >= W)
            if off.any():
                t = int(np.argmax(off))
                raise ValueError(
                    f"pose {t} at (x={p[t, 0]:.3f}, y={p[t, 1]:.3f}) m is off the {H}x{W} map "
                    f"(resolution {res} m, origin ({x0:g}, {y0:g}))"
                )
        cells = np.stack([rows, cols], axis=1)

        def where(t: int) -> str:
            r, c = (int(v) for v in cells[t])
            return f"pose {t} at (x={p[t, 0]:.3f}, y={p[t, 1]:.3f}) m, cell ({r}, {c}),"

        if passable is not None:
            blocked = ~passable[rows, cols]
            if blocked.any():
                raise ValueError(f"{where(int(np.argmax(blocked)))} is on an obstacle")
        pose = np.flatnonzero(np.r_[True, np.any(cells[1:] != cells[:-1], axis=1)])
        if len(pose) < 2:
            raise ValueError("the pose track stays in one cell: no demonstration")
        _warn_gaps(
            cells, pose, connectivity, GAP_WARN_MOVES if warn_gap is None else warn_gap, res, where
        )
        path = [tuple(int(v) for v in cells[0])]
        for i, j in zip(pose[:-1], pose[1:], strict=True):
            seg = line_cells(tuple(cells[i].tolist()), tuple(cells[j].tolist()), connectivity)
            if passable is not None:
                hit = [rc for rc in seg if not passable[rc]]
                if hit:
                    raise ValueError(
                        f"the straight line from {where(i)} to {where(j)[:-1]} crosses the "
                        f"obstacle cell {hit[0]}"
                    )
            path.extend(seg[1:])
        return cls(np.array(path, dtype=np.int64))


GAP_WARN_MOVES = 10
"""Consecutive poses more than this many moves apart make :meth:`Demonstration.from_poses`
warn: at 0.5 m cells, 5 m of track made up along a straight line (a pose dropout, a GPS
jump), where a robot's pose stream at walking speed moves a cell or two between poses."""


def _warn_gaps(cells, pose, connectivity: int, limit: int, res: float, where) -> None:
    """Warn about the longest gap between consecutive distinct pose cells above ``limit``
    moves (Chebyshev distance for 8-connectivity, Manhattan for 4)."""
    if limit <= 0:
        return
    d = np.abs(np.diff(cells[pose], axis=0))
    moves = d.max(axis=1) if connectivity == 8 else d.sum(axis=1)
    over = moves > limit
    if over.any():
        k = int(np.argmax(moves))
        i, j = int(pose[k]), int(pose[k + 1])
        warnings.warn(
            f"{int(over.sum())} gap(s) of more than {limit} moves between consecutive poses "
            f"were filled along straight lines; the longest, {int(moves[k])} moves "
            f"(~{moves[k] * res:.1f} m), from {where(i)[:-1]} to {where(j)[:-1]}: a dropout "
            "in the pose track?",
            RuntimeWarning,
            stacklevel=3,
        )


def line_cells(a, b, connectivity: int = 8) -> list[tuple[int, int]]:
    """Cells on the straight line from ``a`` to ``b`` (both included), each a neighbour of the
    previous one under ``connectivity``."""
    r0, c0 = a
    r1, c1 = b
    dr, dc = abs(r1 - r0), abs(c1 - c0)
    sr = 1 if r1 > r0 else -1
    sc = 1 if c1 > c0 else -1
    out = [(r0, c0)]
    r, c = r0, c0
    if connectivity == 8:
        err = dr - dc
        while (r, c) != (r1, c1):
            e2 = 2 * err
            if e2 > -dc:
                err -= dc
                r += sr
            if e2 < dr:
                err += dr
                c += sc
            out.append((r, c))
        return out
    # 4-connected: step along the axis whose normalised progress lags
    n = dr + dc
    ir = ic = 0
    for _ in range(n):
        # compare (ir + 0.5) / dr with (ic + 0.5) / dc without division
        if dc == 0 or (dr != 0 and (2 * ir + 1) * dc < (2 * ic + 1) * dr):
            r += sr
            ir += 1
        else:
            c += sc
            ic += 1
        out.append((r, c))
    return out
