"""Tables and printed summaries of the pipeline (Markdown + CSV)."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rabrl_jax.experiments.pipeline.config import MODELS
from rabrl_jax.experiments.pipeline.stages import ModelFit

__all__ = [
    "fmt",
    "print_summary",
    "ranking",
    "weight_rows",
    "write_evidence_table",
    "write_table",
]


def fmt(v: float | None, nd: int = 3) -> str:
    """``v`` with ``nd`` decimals, or ``"undefined"`` for None / non-finite values."""
    return "undefined" if v is None or not np.isfinite(v) else f"{v:.{nd}f}"


def write_table(rows: list[dict[str, Any]], stem: Path, title: str) -> str:
    """Write ``rows`` to ``stem.csv`` and ``stem.md``; returns the Markdown text."""
    cols = list(rows[0].keys())
    with open(stem.with_suffix(".csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        w.writerows(rows)
    lines = [
        f"## {title}",
        "",
        "| " + " | ".join(cols) + " |",
        "|" + "|".join("---" for _ in cols) + "|",
    ]
    lines += ["| " + " | ".join(str(r[c]) for c in cols) + " |" for r in rows]
    text = "\n".join(lines) + "\n"
    stem.with_suffix(".md").write_text(text)
    return text


def write_evidence_table(rows: list[dict[str, Any]], out: Path) -> list[str]:
    """Write the demonstration evidence per label (``out/label_evidence.{csv,md}``) when there
    is any; returns its Markdown text as a one-item list (empty: no rows, no file)."""
    if not rows:
        return []
    title = "Demonstration evidence per label (share per terrain, purity)"
    return [write_table(rows, out / "label_evidence", title)]


def weight_rows(channels: Sequence[str], fit: ModelFit, mean: bool = True) -> list[dict]:
    """Rows ``model, <channel>...``: both models' weights, RABRL's entropy (and mean)."""
    rows = []
    for m in MODELS:
        row: dict[str, Any] = {"model": m}
        row |= {ch: fmt(float(w)) for ch, w in zip(channels, fit.weights(m), strict=True)}
        rows.append(row)
    extra = [("rabrl entropy", fit.entropy)] + ([("rabrl posterior mean", fit.mean)] * mean)
    for name, vals in extra:
        vals_row = {ch: fmt(float(h)) for ch, h in zip(channels, vals, strict=True)}
        rows.append({"model": name} | vals_row)
    return rows


def ranking(channels: Sequence[str], fit: ModelFit) -> list[str]:
    """One line per model: the terrain order, whether road > grass > gravel holds (when those
    are the terrains) and whether the unmapped labels get the lowest weight."""
    lines = []
    for m in MODELS:
        wm = fit.weights(m)
        w = dict(zip(channels, wm, strict=True))
        terr = [c for c in channels if not c.startswith("unmapped")]
        order = sorted(terr, key=lambda t: -w[t])
        text = order[0] if order else ""
        for a, b in zip(order[:-1], order[1:], strict=True):
            text += f" {'=' if np.isclose(w[a], w[b]) else '>'} {b}"
        line = f"{m}: terrains ranked {text}"
        if {"road", "grass", "gravel"} <= set(terr):
            ok = w["road"] > w["grass"] > w["gravel"]
            line += f"; road > grass > gravel: {'yes' if ok else 'no'}"
        un = [c for c in channels if c.startswith("unmapped")]
        if un:
            low = float(np.min(wm))
            line += (
                "; unmapped labels at the lowest weight: "
                f"{'yes' if all(w[c] <= low for c in un) else 'no'}"
            )
        lines.append(line)
    return lines


def print_summary(res: Any) -> None:
    """Print a result's weight, Hausdorff and segmentation tables, ranking and notes."""
    for title, rows in (
        ("frames per interval", getattr(res, "intervals_table", None)),
        ("weights", getattr(res, "weights_table", None)),
        ("modified Hausdorff (m)", getattr(res, "hausdorff_table", None)),
        ("segmentation", getattr(res, "segmentation_table", None)),
        ("label evidence", getattr(res, "evidence_table", None)),
    ):
        if not rows:
            continue
        print(f"{title}:")
        for r in rows:
            print("  " + ", ".join(f"{k}={v}" for k, v in r.items()))
    for line in getattr(res, "ranking", ()) or ():
        print(line)
    for line in getattr(res, "notes", ()) or ():
        print(f"note: {line}")
