"""Label counts per ground-truth class of a refinement (§9.2 step 6).

:func:`perception.refine.refine_labels` fills the table when it is given each label's
class; both names are also importable from :mod:`perception.refine`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["ClassCounts", "class_counts"]


@dataclass(frozen=True, eq=False)
class ClassCounts:
    """Label counts per ground-truth class (§9.2 step 6).

    Attributes:
        names: ``C'`` row names (the classes, then ``"noise"`` for labels of no class).
        initial: ``[C']`` labels of the class before refinement.
        discarded: ``[C']`` labels discarded as noisy (``H(m) > epsilon``).
        mapped: ``[C']`` labels assigned to a terrain.
        unmapped: ``[C']`` labels without evidence, kept as they are.
        final: ``[C']`` labels of the class after refinement (distinct terrains its mapped
            labels merged into, plus its unmapped labels).
    """

    names: tuple[str, ...]
    initial: np.ndarray
    discarded: np.ndarray
    mapped: np.ndarray
    unmapped: np.ndarray
    final: np.ndarray

    COLUMNS = ("initial", "discarded", "mapped", "unmapped", "final")

    def rows(self) -> list[dict[str, object]]:
        """The table as a list of ``{"class": name, "initial": n, ...}`` rows."""
        out = []
        for i, name in enumerate(self.names):
            row: dict[str, object] = {"class": name}
            for col in self.COLUMNS:
                row[col] = int(getattr(self, col)[i])
            out.append(row)
        return out


def class_counts(
    assignment: np.ndarray,
    discarded: np.ndarray,
    has_evidence: np.ndarray,
    label_classes: Sequence[int] | np.ndarray,
    class_names: Sequence[str] | None = None,
) -> ClassCounts:
    """Per-class label counts: initial, discarded, mapped, unmapped, final (§9.2 step 6).

    Args:
        assignment: ``[M]`` terrain index per label, -1 if not mapped.
        discarded: ``[M]`` bool.
        has_evidence: ``[M]`` bool.
        label_classes: ``[M]`` ground-truth class per label, -1 for labels of no class
            (reported in a final ``"noise"`` row).
        class_names: Names of classes ``0..C-1``.

    Returns:
        The :class:`ClassCounts`.
    """
    assignment = np.asarray(assignment)
    lc = np.asarray(label_classes)
    if lc.shape != assignment.shape:
        raise ValueError(f"label_classes shape {lc.shape} != {assignment.shape}")
    if lc.size and not np.issubdtype(lc.dtype, np.integer):
        raise ValueError("label_classes must be integers")
    if lc.size and lc.min() < -1:
        raise ValueError("label_classes must be >= -1")
    n_cls = int(lc.max()) + 1 if lc.size else 0
    if class_names is not None:
        if len(class_names) < n_cls:
            raise ValueError(f"{len(class_names)} class names for classes up to {n_cls - 1}")
        n_cls = len(class_names)
        names = list(class_names)
    else:
        names = [f"class {i}" for i in range(n_cls)]
    row_ids = list(range(n_cls))
    if np.any(lc == -1):
        row_ids.append(-1)
        names.append("noise")
    discarded = np.asarray(discarded, dtype=bool)
    has_evidence = np.asarray(has_evidence, dtype=bool)
    cols = {c: np.zeros(len(row_ids), dtype=np.int64) for c in ClassCounts.COLUMNS}
    for r, cid in enumerate(row_ids):
        sel = lc == cid
        cols["initial"][r] = sel.sum()
        cols["discarded"][r] = (sel & discarded).sum()
        cols["mapped"][r] = (sel & (assignment >= 0)).sum()
        cols["unmapped"][r] = (sel & ~has_evidence).sum()
        cols["final"][r] = len(np.unique(assignment[sel & (assignment >= 0)]))
        cols["final"][r] += cols["unmapped"][r]
    return ClassCounts(names=tuple(names), **cols)
