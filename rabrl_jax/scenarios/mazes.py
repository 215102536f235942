"""Maze layouts for long-path tests and benchmarks (the solver's hard cases, §2 "Convergence")."""

from __future__ import annotations

import numpy as np

__all__ = ["serpentine"]


def serpentine(H: int, W: int) -> tuple[np.ndarray, np.ndarray]:
    """A serpentine maze and the demonstration that walks all of it.

    Walls fill every odd row except one gap, alternating between the right and the left end,
    so the only route from ``(0, 0)`` runs along every even row in turn.

    Args:
      H: rows (odd, so that the maze ends on a corridor row).
      W: columns.

    Returns:
      ``(passable [H, W] bool, cells [T, 2] int)``: the mask and the whole serpentine from
      ``(0, 0)``.
    """
    if H < 1 or W < 1:
        raise ValueError(f"a serpentine needs H, W >= 1, got {H}x{W}")
    pas = np.ones((H, W), bool)
    cells = []
    for i in range(0, H, 2):
        cols = range(W) if (i // 2) % 2 == 0 else range(W - 1, -1, -1)
        cells.extend((i, j) for j in cols)
        if i + 1 < H:
            gap = W - 1 if (i // 2) % 2 == 0 else 0
            pas[i + 1] = False
            pas[i + 1, gap] = True
            cells.append((i + 1, gap))
    return pas, np.array(cells)
