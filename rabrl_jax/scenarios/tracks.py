"""Track files: the one CSV reader for demonstrations (scenario files) and paths (``rabrl
check``).

The format::

    row,col          # a header naming the columns: row,col (grid cells) or x,y (metres)
    9,19             # one cell or pose a line, comma-separated
    9.0,18           # cells may be written as integral floats (9.0); 9.5 is refused
    ...

- The header is required and names the columns, in any order (``col,row`` is read as
  meant); further columns (``yaw``, ``stamp``, ...) are ignored. Names are case-insensitive.
  A header naming both pairs (``x,y,row,col``) or one column twice is refused.
- The separator is a comma. A file with another (``;``, tab) is refused, naming the line.
- Every line has as many values as the header; a short line is refused, naming it. Blank
  lines are skipped. The file is UTF-8, with or without a byte-order mark (Excel's "CSV
  UTF-8").
- Values are finite numbers (NaN and inf are refused, naming the line). A cell repeating the
  one before it is refused (a track of cells moves every line; poses may repeat a cell).
"""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import numpy as np

__all__ = ["Track", "read_track"]

UNITS = {("row", "col"): "cells", ("x", "y"): "metres"}
"""The column pairs a header may name, and the units they mean."""


@dataclasses.dataclass(frozen=True, eq=False)
class Track:
    """A track read from a CSV file.

    Attributes:
      path: the file.
      units: ``"cells"`` (``values`` are integral ``(row, col)``) or ``"metres"``
        (``(x, y)`` poses).
      values: ``[T, 2]`` float64 in the column order ``(row, col)`` or ``(x, y)``.
      lines: ``[T]`` the file's line number of each entry (for messages).
    """

    path: Path
    units: str
    values: np.ndarray
    lines: np.ndarray

    @property
    def cells(self) -> np.ndarray:
        """``[T, 2]`` int64 cells (``units == "cells"`` only)."""
        if self.units != "cells":
            raise ValueError(f"{self.path}: holds poses in metres, not cells")
        return self.values.astype(np.int64)


def _rows(path: Path) -> list[tuple[int, list[str]]]:
    try:  # utf-8-sig: a byte-order mark is skipped
        with open(path, newline="", encoding="utf-8-sig") as fh:
            return [
                (i, r) for i, r in enumerate(csv.reader(fh), start=1) if any(x.strip() for x in r)
            ]
    except UnicodeDecodeError as e:
        raise ValueError(f"{path}: not UTF-8 text ({e.reason} at byte {e.start})") from None


def _columns(path: Path, line: int, header: list[str]) -> tuple[str, list[int]]:
    names = [h.strip().lower() for h in header]
    named = [pair for pair in UNITS if all(n in names for n in pair)]
    if len(named) > 1:  # which one was meant? they may disagree
        raise ValueError(
            f"{path}: line {line}: the header names both row,col (cells) and x,y (metres): "
            f"keep only the pair the track is in, got {','.join(header)!r}"
        )
    for n in sorted({n for pair in named for n in pair}):
        if names.count(n) > 1:
            raise ValueError(f"{path}: line {line}: the header names column '{n}' twice")
    for pair, units in UNITS.items():
        if all(n in names for n in pair):
            return units, [names.index(n) for n in pair]
    text = ",".join(header)
    hint = ""
    if len(header) == 1 and any(s in text for s in ";\t|"):
        hint = " (the separator must be a comma)"
    raise ValueError(
        f"{path}: line {line}: the header must name the columns row,col or x,y (cells or "
        f"metres), got {text!r}{hint}"
    )


def read_track(path) -> Track:
    """Read a track CSV (module docstring for the format).

    Raises:
      FileNotFoundError: when the file does not exist.
      ValueError: naming the file and line: no or a bad header, another separator, a short
        line, a non-numeric or non-finite value, a cell that is not an integer or repeats the
        cell before it, no entries.
    """
    p = Path(path)
    if p.is_dir():
        raise ValueError(f"{p} is a folder, not a track file (a CSV with a row,col or x,y header)")
    if not p.is_file():
        raise FileNotFoundError(f"track file not found: {p}")
    rows = _rows(p)
    if not rows:
        raise ValueError(f"{p}: empty file (expected a row,col or x,y header)")
    head_line, header = rows[0]
    units, cols = _columns(p, head_line, header)
    values, lines = [], []
    for i, r in rows[1:]:
        if len(r) < len(header):
            sep = " (the separator must be a comma)" if any(s in "".join(r) for s in ";\t") else ""
            raise ValueError(
                f"{p}: line {i}: {len(r)} value(s) {','.join(r)!r} for the {len(header)} "
                f"columns of the header {','.join(header)}{sep}"
            )
        try:
            v = [float(r[c]) for c in cols]
        except ValueError:
            raise ValueError(f"{p}: line {i}: non-numeric value in {','.join(r)!r}") from None
        if not all(np.isfinite(v)):
            raise ValueError(f"{p}: line {i}: NaN or inf in {','.join(r)!r}")
        if units == "cells" and any(x != int(x) for x in v):
            raise ValueError(f"{p}: line {i}: cells must be integers, got {','.join(r)!r}")
        if units == "cells" and any(abs(x) >= 2**53 for x in v):  # int64 would wrap (1e20)
            raise ValueError(f"{p}: line {i}: {','.join(r)!r} is no cell of any map")
        if units == "cells" and values and v == values[-1]:  # was "not a move to a neighbour"
            raise ValueError(
                f"{p}: line {i}: cell ({int(v[0])}, {int(v[1])}) repeats line {lines[-1]}: a "
                "track of cells moves one cell a line (a stop has no move); drop the repeat"
            )
        values.append(v)
        lines.append(i)
    if not values:
        raise ValueError(f"{p}: no entries after the header")
    return Track(p, units, np.array(values, np.float64), np.array(lines))
