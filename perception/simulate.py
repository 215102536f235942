"""Over-segmentation simulator (§9.3).

Stands in for the unsupervised segmenter so that refinement can be tested alone. Each
ground-truth class image is cut into SLIC superpixels (``skimage.segmentation.slic``); each
superpixel takes the majority ground-truth class and then one abstract label:

* with probability ``p_good`` (Bernoulli success): a class is drawn from the row of the
  confusion matrix for the true class (misclassification), then one of that class's
  ``n_c`` over-segmentation labels is drawn by a Binomial(``n_c - 1``, ``q``) over their
  indices (over-segmentation);
* otherwise: one of ``n_noisy`` noisy labels shared by all classes, uniformly.

Label numbering: class ``c``'s labels are ``offset_c .. offset_c + n_c - 1`` in class
order, followed by the noisy labels.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from skimage.segmentation import slic

from perception.classes import CLASS_NAMES, N_CLASSES, TERRAIN_CLASSES

__all__ = [
    "LabelSpace",
    "OversegConfig",
    "SimulatedFrame",
    "draw_labels",
    "experiment_config",
    "label_space",
    "majority_classes",
    "simulate_frame",
    "simulate_stream",
    "superpixels",
]

# Palette used to turn a class image into a colour image for SLIC (distinct colours).
_PALETTE = np.array(
    [
        [0.2, 0.7, 0.2],
        [0.6, 0.6, 0.55],
        [0.25, 0.25, 0.3],
        [0.5, 0.7, 1.0],
        [0.7, 0.3, 0.2],
        [0.0, 0.0, 0.0],
        [1.0, 1.0, 0.0],
        [1.0, 0.0, 1.0],
        [0.0, 1.0, 1.0],
        [1.0, 1.0, 1.0],
    ]
)


@dataclass(frozen=True)
class OversegConfig:
    """Settings of the over-segmentation simulator (§9.3).

    Attributes:
        labels_per_class: ``n_c`` over-segmentation labels for each class ``c`` (>= 1).
        q: Binomial success probability over a class's label indices, in ``[0, 1]``.
        p_good: Probability that a superpixel gets a class label rather than a noisy one.
        n_noisy: Number of noisy labels shared by all classes (needed when ``p_good < 1``).
        confusion: ``C x C`` row-stochastic matrix ``P(drawn class | true class)``, or None
            for no misclassification (identity).
        n_segments: Approximate number of SLIC superpixels per image.
        compactness: SLIC compactness.
    """

    labels_per_class: tuple[int, ...] = (4, 4, 4, 1, 1, 1)
    q: float = 0.8
    p_good: float = 1.0
    n_noisy: int = 0
    confusion: tuple[tuple[float, ...], ...] | None = None
    n_segments: int = 400
    compactness: float = 10.0

    def __post_init__(self) -> None:
        n = self.labels_per_class
        if len(n) < 1 or any(int(x) != x or x < 1 for x in n):
            raise ValueError(f"labels_per_class must be positive integers, got {n}")
        if not 0.0 <= self.q <= 1.0:
            raise ValueError(f"q must be in [0, 1], got {self.q}")
        if not 0.0 <= self.p_good <= 1.0:
            raise ValueError(f"p_good must be in [0, 1], got {self.p_good}")
        if int(self.n_noisy) != self.n_noisy or self.n_noisy < 0:
            raise ValueError(f"n_noisy must be a non-negative integer, got {self.n_noisy}")
        if self.p_good < 1.0 and self.n_noisy == 0:
            raise ValueError("p_good < 1 needs at least one noisy label (n_noisy > 0)")
        if self.confusion is not None:
            c = np.asarray(self.confusion, dtype=float)
            if c.shape != (len(n), len(n)):
                raise ValueError(f"confusion must be {len(n)}x{len(n)}, got {c.shape}")
            if not np.all(np.isfinite(c)) or np.any(c < 0):
                raise ValueError("confusion must be finite and non-negative")
            if not np.allclose(c.sum(axis=1), 1.0, atol=1e-9):
                raise ValueError("confusion rows must sum to 1")
        if int(self.n_segments) < 1:
            raise ValueError(f"n_segments must be positive, got {self.n_segments}")
        if not self.compactness > 0:
            raise ValueError(f"compactness must be positive, got {self.compactness}")

    @property
    def n_classes(self) -> int:
        """Number of ground-truth classes ``C``."""
        return len(self.labels_per_class)

    def confusion_matrix(self) -> np.ndarray:
        """The ``[C, C]`` confusion matrix (identity when none was given)."""
        if self.confusion is None:
            return np.eye(self.n_classes)
        return np.asarray(self.confusion, dtype=float)


class LabelSpace(NamedTuple):
    """The abstract labels a configuration produces.

    Attributes:
        label_class: ``[M]`` class each label was made for, -1 for noisy labels.
        label_index: ``[M]`` index within its class (or among the noisy labels).
        offsets: ``[C]`` first label of each class.
        names: ``M`` names like ``"grass/3"`` or ``"noise/0"``.
    """

    label_class: np.ndarray
    label_index: np.ndarray
    offsets: np.ndarray
    names: tuple[str, ...]

    @property
    def n_labels(self) -> int:
        """Number of labels ``M``."""
        return int(len(self.label_class))

    @property
    def noisy(self) -> np.ndarray:
        """Indices of the noisy labels."""
        return np.flatnonzero(self.label_class == -1)


def label_space(config: OversegConfig, class_names: Sequence[str] | None = None) -> LabelSpace:
    """Label numbering of a configuration (class labels in class order, then noise)."""
    n = np.asarray(config.labels_per_class, dtype=np.int64)
    if class_names is None:
        class_names = CLASS_NAMES if len(n) == N_CLASSES else [f"c{i}" for i in range(len(n))]
    offsets = np.concatenate([[0], np.cumsum(n)[:-1]])
    cls = np.concatenate([np.full(k, c) for c, k in enumerate(n)] + [np.full(config.n_noisy, -1)])
    idx = np.concatenate([np.arange(k) for k in n] + [np.arange(config.n_noisy)])
    names = tuple(
        f"{class_names[c]}/{i}" if c >= 0 else f"noise/{i}"
        for c, i in zip(cls.tolist(), idx.tolist(), strict=True)
    )
    return LabelSpace(cls.astype(np.int64), idx.astype(np.int64), offsets, names)


def experiment_config(
    experiment: int, n_segments: int = 400, compactness: float = 10.0
) -> OversegConfig:
    """The source's settings for simulator experiment 1, 2 or 3 (§9.3).

    Six classes (grass, gravel, road, sky, building, unlabeled); ``n_c = 4``, ``q = 0.8``
    for the terrains and ``n_c = 1`` otherwise. Experiment 1: over-segmentation only;
    2: plus two noisy labels with ``p_good = 0.8``; 3: plus misclassification among the
    terrains with the source's confusion matrix (other classes are never confused).
    """
    base = {"labels_per_class": (4, 4, 4, 1, 1, 1), "q": 0.8}
    base |= {"n_segments": n_segments, "compactness": compactness}
    if experiment == 1:
        return OversegConfig(**base)
    if experiment == 2:
        return OversegConfig(**base, p_good=0.8, n_noisy=2)
    if experiment == 3:
        conf = np.eye(N_CLASSES)
        terr = np.array([[0.8, 0.1, 0.1], [0.05, 0.8, 0.15], [0.05, 0.15, 0.8]])
        t = np.asarray(TERRAIN_CLASSES)
        conf[np.ix_(t, t)] = terr
        return OversegConfig(
            **base, p_good=0.8, n_noisy=2, confusion=tuple(map(tuple, conf.tolist()))
        )
    raise ValueError(f"experiment must be 1, 2 or 3, got {experiment}")


def _check_gt(gt: np.ndarray, n_classes: int) -> np.ndarray:
    g = np.asarray(gt)
    if g.ndim != 2 or g.size == 0:
        raise ValueError(f"ground truth must be a non-empty [h, w] image, got shape {g.shape}")
    if not np.issubdtype(g.dtype, np.integer):
        raise ValueError(f"ground truth must be integer classes, got dtype {g.dtype}")
    if g.min() < 0 or g.max() >= n_classes:
        raise ValueError(
            f"ground-truth classes must be in [0, {n_classes}), got [{g.min()}, {g.max()}]"
        )
    return g.astype(np.int64, copy=False)


def superpixels(
    gt: np.ndarray,
    n_segments: int = 400,
    compactness: float = 10.0,
    image: np.ndarray | None = None,
) -> np.ndarray:
    """SLIC superpixels of a ground-truth class image (or of a colour image of it).

    Args:
        gt: ``[h, w]`` int class image.
        n_segments: Approximate number of superpixels.
        compactness: SLIC compactness.
        image: Optional ``[h, w, 3]`` RGB image to segment instead of the colour-coded
            class image.

    Returns:
        ``[h, w]`` int64 superpixel ids ``0..S-1``.
    """
    g = np.asarray(gt)
    if image is None:
        pal = _PALETTE[np.arange(int(g.max()) + 1) % len(_PALETTE)]
        img = pal[g]
    else:
        img = np.asarray(image)
        if img.shape != (*g.shape, 3):
            raise ValueError(f"image must be {(*g.shape, 3)}, got {img.shape}")
        img = img.astype(float) / (255.0 if img.dtype == np.uint8 else 1.0)
    seg = slic(
        img,
        n_segments=int(n_segments),
        compactness=float(compactness),
        start_label=0,
        channel_axis=-1,
        convert2lab=True,
    )
    # Relabel to consecutive ids.
    _, seg = np.unique(seg, return_inverse=True)
    return seg.reshape(g.shape).astype(np.int64)


def majority_classes(segments: np.ndarray, gt: np.ndarray, n_classes: int) -> np.ndarray:
    """Majority ground-truth class of each superpixel (ties: lowest class id).

    Args:
        segments: ``[h, w]`` superpixel ids ``0..S-1``.
        gt: ``[h, w]`` classes in ``[0, n_classes)``.
        n_classes: ``C``.

    Returns:
        ``[S]`` int64 classes.
    """
    s = np.asarray(segments).ravel()
    n_seg = int(s.max()) + 1
    hist = np.bincount(s * n_classes + np.asarray(gt).ravel(), minlength=n_seg * n_classes)
    return np.argmax(hist.reshape(n_seg, n_classes), axis=1).astype(np.int64)


def _categorical(rng: np.random.Generator, probs: np.ndarray) -> np.ndarray:
    """One draw per row of ``probs`` ``[S, C]``."""
    cdf = np.cumsum(probs, axis=1)
    u = rng.random(len(probs))[:, None] * cdf[:, -1:]
    return np.minimum((u >= cdf).sum(axis=1), probs.shape[1] - 1)


def draw_labels(classes: np.ndarray, config: OversegConfig, rng: np.random.Generator) -> np.ndarray:
    """Draw one abstract label per superpixel given its (majority) class (§9.3).

    Args:
        classes: ``[S]`` int true class per superpixel.
        config: Simulator settings.
        rng: Random generator.

    Returns:
        ``[S]`` int64 labels in the numbering of :func:`label_space`.
    """
    classes = np.asarray(classes, dtype=np.int64)
    n = np.asarray(config.labels_per_class, dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(n)[:-1]])
    good = rng.random(len(classes)) < config.p_good
    drawn = _categorical(rng, config.confusion_matrix()[classes])
    index = rng.binomial(n[drawn] - 1, config.q)
    labels = offsets[drawn] + index
    if config.n_noisy > 0:
        noisy = n.sum() + rng.integers(0, config.n_noisy, size=len(classes))
        labels = np.where(good, labels, noisy)
    return labels.astype(np.int64)


class SimulatedFrame(NamedTuple):
    """One simulated frame.

    Attributes:
        labels: ``[h, w]`` abstract label image.
        segments: ``[h, w]`` superpixel ids.
        segment_class: ``[S]`` majority class per superpixel.
        segment_label: ``[S]`` drawn label per superpixel.
        majority: ``[h, w]`` majority-class image (the ground truth as the superpixels
            see it).
    """

    labels: np.ndarray
    segments: np.ndarray
    segment_class: np.ndarray
    segment_label: np.ndarray
    majority: np.ndarray


def simulate_frame(
    gt: np.ndarray,
    config: OversegConfig,
    rng: np.random.Generator,
    image: np.ndarray | None = None,
) -> SimulatedFrame:
    """Simulate an over-segmentation of one ground-truth image (§9.3).

    Args:
        gt: ``[h, w]`` int classes in ``[0, C)``.
        config: Simulator settings.
        rng: Random generator (``np.random.default_rng(seed)``).
        image: Optional ``[h, w, 3]`` RGB frame for SLIC instead of the class image.

    Returns:
        The :class:`SimulatedFrame`.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError("rng must be a numpy Generator, e.g. np.random.default_rng(0)")
    g = _check_gt(gt, config.n_classes)
    seg = superpixels(g, config.n_segments, config.compactness, image)
    seg_cls = majority_classes(seg, g, config.n_classes)
    seg_lab = draw_labels(seg_cls, config, rng)
    return SimulatedFrame(seg_lab[seg], seg, seg_cls, seg_lab, seg_cls[seg])


def simulate_stream(
    gts: Sequence[np.ndarray] | np.ndarray,
    config: OversegConfig,
    seed: int | np.random.Generator = 0,
) -> list[SimulatedFrame]:
    """Simulate every frame of a ground-truth stream with one seeded generator."""
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    return [simulate_frame(g, config, rng) for g in gts]
