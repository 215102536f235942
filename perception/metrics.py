"""Segmentation metrics over image streams (§9.4, equations (4.6)-(4.12)).

Over a stream, each ground-truth class ``T_i`` and each label ``S_j`` is a supervoxel (its
pixels over all frames). Everything follows from the joint pixel count ``n[i, j]`` of
(class, label) pairs.

* 3D segmentation accuracy of class ``T_i`` (4.6)-(4.7): the share of ``T_i``'s volume
  covered by the labels whose largest overlap is with ``T_i``:
  ``ACC(T_i) = sum_{j : argmax_i' n[i', j] = i} n[i, j] / sum_j n[i, j]``.
* With ``p(i, j) = n[i, j] / N``: over-segmentation entropy
  ``H(S|T) = -sum_ij p(i, j) log2 (p(i, j) / p(i))`` and under-segmentation entropy
  ``H(T|S) = -sum_ij p(i, j) log2 (p(i, j) / p(j))`` (4.8)-(4.12), in bits; 0 is perfect,
  lower is better.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import NamedTuple

import numpy as np

__all__ = [
    "SegmentationMetrics",
    "conditional_entropies",
    "joint_counts",
    "segmentation_accuracy",
    "segmentation_metrics",
]


class SegmentationMetrics(NamedTuple):
    """Stream segmentation metrics.

    Attributes:
        accuracy: ``[C]`` 3D segmentation accuracy per class (4.6)-(4.7); NaN for classes
            with no pixels.
        mean_accuracy: Mean accuracy over the classes present.
        over_entropy: ``H(S|T)`` in bits (over-segmentation).
        under_entropy: ``H(T|S)`` in bits (under-segmentation).
        joint: ``[C, L]`` int64 joint pixel counts.
    """

    accuracy: np.ndarray
    mean_accuracy: float
    over_entropy: float
    under_entropy: float
    joint: np.ndarray


def joint_counts(
    gt_stream: Iterable[np.ndarray],
    label_stream: Iterable[np.ndarray],
    n_classes: int | None = None,
    n_labels: int | None = None,
) -> np.ndarray:
    """Joint pixel counts of (ground-truth class, label) over a stream.

    Args:
        gt_stream: Frames ``[h, w]`` of int classes; negative pixels are ignored.
        label_stream: Frames ``[h, w]`` of int labels, same shapes; negative ignored.
        n_classes: ``C`` (default: largest class + 1).
        n_labels: ``L`` (default: largest label + 1).

    Returns:
        ``[C, L]`` int64 counts.
    """
    pairs_c, pairs_l = [], []
    n_frames = 0
    for g, s in zip(gt_stream, label_stream, strict=True):
        g, s = np.asarray(g), np.asarray(s)
        if g.shape != s.shape:
            raise ValueError(f"frame {n_frames}: gt shape {g.shape} != label shape {s.shape}")
        for name, a in (("gt", g), ("label", s)):
            if not np.issubdtype(a.dtype, np.integer):
                raise ValueError(f"frame {n_frames}: {name} must be integer, got {a.dtype}")
        ok = (g >= 0) & (s >= 0)
        pairs_c.append(g[ok].astype(np.int64))
        pairs_l.append(s[ok].astype(np.int64))
        n_frames += 1
    if n_frames == 0:
        raise ValueError("empty stream")
    c = np.concatenate(pairs_c)
    lab = np.concatenate(pairs_l)
    nc = (int(c.max()) + 1 if c.size else 0) if n_classes is None else int(n_classes)
    nl = (int(lab.max()) + 1 if lab.size else 0) if n_labels is None else int(n_labels)
    if c.size and (c.max() >= nc or lab.max() >= nl):
        raise ValueError(f"classes/labels out of range for n_classes={nc}, n_labels={nl}")
    return np.bincount(c * nl + lab, minlength=nc * nl).reshape(nc, nl).astype(np.int64)


def _check_joint(joint: np.ndarray) -> np.ndarray:
    j = np.asarray(joint)
    if j.ndim != 2:
        raise ValueError(f"joint counts must be [C, L], got shape {j.shape}")
    j = j.astype(float)
    if not np.all(np.isfinite(j)) or np.any(j < 0):
        raise ValueError("joint counts must be finite and non-negative")
    return j


def segmentation_accuracy(joint: np.ndarray) -> np.ndarray:
    """3D segmentation accuracy per class (4.6)-(4.7) from joint counts ``[C, L]``.

    A label belongs to the class it overlaps most (ties: lowest class id; labels with no
    pixels belong to none).

    Returns:
        ``[C]`` float in ``[0, 1]``, NaN for classes with no pixels.
    """
    j = _check_joint(joint)
    owner = np.argmax(j, axis=0)
    owned = np.zeros_like(j, dtype=bool)
    owned[owner, np.arange(j.shape[1])] = j.sum(axis=0) > 0
    size = j.sum(axis=1)
    covered = np.where(owned, j, 0.0).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(size > 0, covered / np.where(size > 0, size, 1.0), np.nan)


def conditional_entropies(joint: np.ndarray) -> tuple[float, float]:
    """Over- and under-segmentation entropies ``(H(S|T), H(T|S))`` in bits (4.8)-(4.12).

    Args:
        joint: ``[C, L]`` joint counts of (class, label).

    Returns:
        ``(H(S|T), H(T|S))``.
    """
    j = _check_joint(joint)
    total = j.sum()
    if total <= 0:
        raise ValueError("joint counts are all zero")
    p = j / total
    pt = p.sum(axis=1, keepdims=True)
    ps = p.sum(axis=0, keepdims=True)
    nz = p > 0
    safe = np.where(nz, p, 1.0)
    h_s_given_t = -np.sum(np.where(nz, p * np.log2(safe / np.where(nz, pt, 1.0)), 0.0))
    h_t_given_s = -np.sum(np.where(nz, p * np.log2(safe / np.where(nz, ps, 1.0)), 0.0))
    return float(max(h_s_given_t, 0.0)), float(max(h_t_given_s, 0.0))


def segmentation_metrics(
    gt_stream: Iterable[np.ndarray],
    label_stream: Iterable[np.ndarray],
    n_classes: int | None = None,
    n_labels: int | None = None,
) -> SegmentationMetrics:
    """All stream metrics (4.6)-(4.12); see :func:`joint_counts` for the arguments."""
    joint = joint_counts(gt_stream, label_stream, n_classes, n_labels)
    acc = segmentation_accuracy(joint)
    h_st, h_ts = conditional_entropies(joint)
    present = ~np.isnan(acc)
    mean = float(acc[present].mean()) if present.any() else float("nan")
    return SegmentationMetrics(acc, mean, h_st, h_ts, joint)
