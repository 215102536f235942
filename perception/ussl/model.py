"""USSL model, configuration and stream fitting (§9.5).

See :mod:`perception.ussl` for the method.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from perception.ussl.classify import label_band, nearest
from perception.ussl.features import (
    BlockFeatures,
    BlockScaled,
    ColourTextureFeatures,
    FeatureExtractor,
    InvariantFeatures,
)
from perception.ussl.labels import (
    GlobalGraph,
    block_variances,
    cluster_components,
    global_labels,
    merge_labels,
    seed_components,
    weighted_means,
)
from perception.ussl.local import LocalModels, agglomerate
from perception.ussl.ranges import (
    allowed_at_range,
    fold_targets,
    range_sums,
    superpixel_bins,
)
from perception.ussl.superpixels import (
    FrameSuperpixels,
    frame_superpixel_pair,
    frame_superpixels,
    temporal_edges,
)

RANGE_STEPS = ("cluster", "fold", "classify")


@dataclass(frozen=True)
class USSLConfig:
    """USSL settings.

    Attributes:
        n_segments: Approximate SLIC superpixels per frame.
        compactness: SLIC compactness.
        window: Window length ``p`` in frames (even, >= 2); windows start every ``p / 2``.
        delta: Edge pruning threshold of the global graph (4.19), in ``[0, 1]``.
        min_label_fraction: Global labels with less than this fraction of all local-model
            pixels are folded into the nearest other label (0 keeps all).
        temporal: Join superpixels of consecutive frames in the window RAG.
        slack: Subtracted from the learned merge threshold of the ``"looser"`` rule (see
            :func:`agglomerate`): a superpixel whose nearest neighbour merged elsewhere
            first can still join.
        merge_rule: ``"looser"`` (the looser of the two clusters' history means, less
            ``slack``), ``"history"`` (not significantly below either history, no slack)
            or ``"stream"`` (one history per window; merge while at least its mean); see
            :func:`agglomerate`.
        merge_z: Standard deviations of the ``"history"`` test (see :func:`agglomerate`).
        majority: Join local models of overlapping windows only through edges that hold
            the majority of the shared pixels at both ends (see :func:`prune_edges`).
        features: Default feature extractor: ``"concat"`` (:class:`ColourTextureFeatures`,
            Euclidean), ``"blocks"`` (:class:`BlockFeatures`, per-block distances) or
            ``"invariant"`` (:class:`InvariantFeatures`: chromaticity that exposure does
            not move, Hellinger histograms, block-scaled).
        label_z: When set, global labels whose prototypes are as close as their own
            members are merged, at this many standard deviations (see
            :func:`merge_labels`); None keeps the connected components as they are.
        seed_z: When set, the components are grouped largest first, each joining the
            nearest group only within the chains' own spread at this many standard
            deviations, before small labels are folded (see :func:`seed_components`).
        cluster_z: When set, the components are grouped by average linkage of their
            prototypes (each block scaled by its within-component variance), the merges
            kept while they pass the history test at this many standard deviations,
            before small labels are folded (see :func:`cluster_components`).
        fine_rows: Optional band of image rows ``(r0, r1)`` (the far ground near the
            horizon, :func:`perception.camera.far_band`) that :meth:`USSLModel.classify`
            labels on superpixels of their own (see :func:`frame_superpixels`); and
            :class:`StreamFitter` learns on, when set there. None: one SLIC per frame.
        fine_factor: How many times smaller in area the band's superpixels are.
        fine_flat: How many times more a vertical pixel step counts than a horizontal one
            in the band's SLIC (its ``spacing``): > 1 gives flat superpixels, which
            cover less range for the same number of pixels.
        range_steps: Which steps compare at each range when :class:`StreamFitter` is given
            range bins: ``"cluster"`` (the component clustering), ``"fold"`` (small labels
            fold into the nearest comparable label), ``"classify"`` (a superpixel takes
            only a label seen at its range); see :mod:`perception.ussl.ranges`.
        range_gate: Whether groups never seen at one range are kept apart by the
            ``"cluster"`` and ``"fold"`` steps (False: compared on their mean features).
    """

    n_segments: int = 150
    compactness: float = 10.0
    window: int = 6
    delta: float = 0.1
    min_label_fraction: float = 0.005
    temporal: bool = True
    slack: float = 0.1
    merge_rule: str = "looser"
    merge_z: float = 2.0
    majority: bool = False
    features: str = "concat"
    label_z: float | None = None
    seed_z: float | None = None
    cluster_z: float | None = None
    fine_rows: tuple[int, int] | None = None
    fine_factor: float = 4.0
    fine_flat: float = 1.0
    range_steps: tuple[str, ...] = RANGE_STEPS
    range_gate: bool = True

    def extractor(self) -> FeatureExtractor:
        """The default extractor of :attr:`features`."""
        return {"blocks": BlockFeatures, "invariant": InvariantFeatures}.get(
            self.features, ColourTextureFeatures
        )()

    def __post_init__(self) -> None:
        if self.merge_rule not in ("looser", "history", "stream"):
            raise ValueError(f"merge_rule must be looser, history or stream: {self.merge_rule!r}")
        if self.features not in ("concat", "blocks", "invariant"):
            raise ValueError(
                f"features must be 'concat', 'blocks' or 'invariant', got {self.features!r}"
            )
        for name in ("label_z", "seed_z", "cluster_z"):
            v = getattr(self, name)
            if v is not None and not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be None or finite and >= 0, got {v}")
        object.__setattr__(self, "range_steps", tuple(self.range_steps))
        if not set(self.range_steps) <= set(RANGE_STEPS):
            raise ValueError(f"range_steps must be among {RANGE_STEPS}, got {self.range_steps}")
        if self.fine_rows is not None and (
            len(self.fine_rows) != 2 or int(self.fine_rows[0]) < 0
            or int(self.fine_rows[1]) < int(self.fine_rows[0])
        ):  # fmt: skip
            raise ValueError(f"fine_rows must be (r0, r1) with 0 <= r0 <= r1, got {self.fine_rows}")
        if not (np.isfinite(self.fine_factor) and self.fine_factor >= 1.0):
            raise ValueError(f"fine_factor must be finite and >= 1, got {self.fine_factor}")
        if not (np.isfinite(self.fine_flat) and self.fine_flat > 0):
            raise ValueError(f"fine_flat must be finite and positive, got {self.fine_flat}")
        if int(self.n_segments) < 2:
            raise ValueError(f"n_segments must be >= 2, got {self.n_segments}")
        if not self.compactness > 0:
            raise ValueError(f"compactness must be positive, got {self.compactness}")
        if int(self.window) < 2 or int(self.window) % 2:
            raise ValueError(f"window must be even and >= 2, got {self.window}")
        if not 0.0 <= self.delta <= 1.0:
            raise ValueError(f"delta must be in [0, 1], got {self.delta}")
        if not 0.0 <= self.min_label_fraction < 1.0:
            raise ValueError(f"min_label_fraction must be in [0, 1), got {self.min_label_fraction}")


@dataclass(frozen=True, eq=False)
class USSLModel:
    """A learned USSL model: the global labels' feature vectors.

    Attributes:
        features: ``[L, F]`` feature vector of each global label.
        sizes: ``[L]`` pixels of each label's local models.
        config: The settings it was learned with.
        extractor: The feature extractor.
        bins: ``[h, w]`` range bin of every pixel when it was learned with range bins
            (:class:`StreamFitter`'s ``bins``), else None.
        range_counts: ``[L, B]`` pixels of each label per range bin, or None. With both,
            a superpixel is labelled only by a label seen at its range
            (:func:`perception.ussl.ranges.allowed_at_range`).
    """

    features: np.ndarray
    sizes: np.ndarray
    config: USSLConfig
    extractor: FeatureExtractor = field(default_factory=ColourTextureFeatures)
    bins: np.ndarray | None = None
    range_counts: np.ndarray | None = None

    @property
    def n_labels(self) -> int:
        """Number of global labels ``L``."""
        return int(self.features.shape[0])

    def classify_features(self, features: np.ndarray) -> np.ndarray:
        """Nearest global label ``[n]`` of feature vectors ``[n, F]`` (the extractor's
        distance; squared L2 for one without)."""
        x = np.asarray(features, dtype=float)
        if x.ndim != 2 or x.shape[1] != self.features.shape[1]:
            raise ValueError(f"features must be [n, {self.features.shape[1]}], got {x.shape}")
        return nearest(self.extractor, x, self.features)

    def classify_superpixels(self, sp: FrameSuperpixels) -> np.ndarray:
        """Label image ``[h, w]`` of a frame's superpixels."""
        return self._classify(sp)[sp.segments]

    def _classify(self, sp: FrameSuperpixels) -> np.ndarray:
        """Nearest label ``[S]`` of each superpixel (among those seen at its range)."""
        allowed = self.allowed(sp)
        if allowed is None:
            return self.classify_features(sp.features)
        return nearest(self.extractor, sp.features, self.features, allowed=allowed)

    def allowed(self, sp: FrameSuperpixels) -> np.ndarray | None:
        """``[S, L]`` labels seen at each superpixel's range, or None without range bins."""
        if self.bins is None or self.range_counts is None:
            return None
        if "classify" not in self.config.range_steps:
            return None
        nb = self.range_counts.shape[1]
        return allowed_at_range(
            superpixel_bins(sp.segments, self.bins, sp.n, nb), self.range_counts
        )

    def classify(self, image: np.ndarray) -> np.ndarray:
        """Label image ``[h, w]`` int64 of a new RGB frame (nearest global label).

        With ``config.fine_rows`` the band's rows are labelled on finer superpixels (see
        :func:`frame_superpixels`), each choosing the nearest among the labels of the
        frame's superpixels it overlaps and of their neighbours: it can tell apart what
        one large superpixel there mixed, but takes no label its surroundings do not
        show (a small superpixel's histograms are noisier than those the labels learned).
        """
        return self.label_frame(image)[0]

    def label_frame(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`classify`, with the superpixels that labelled the frame: ``(labels [h, w],
        segments [h, w], features [S, F])`` (with ``config.fine_rows``, the frame's
        superpixels with the band cut finer)."""
        cfg = self.config
        plain, fine = frame_superpixel_pair(
            image, self.extractor, cfg.n_segments, cfg.compactness, cfg.fine_rows, cfg.fine_factor,
            True, cfg.fine_flat,
        )  # fmt: skip
        if fine is None:
            return self.classify_superpixels(plain), plain.segments, plain.features
        r0, r1 = cfg.fine_rows
        band = (max(int(r0), 0), min(int(r1), image.shape[0]))
        return label_band(self, plain, fine, band), fine.segments, fine.features


@dataclass(frozen=True, eq=False)
class USSLResult:
    """Result of :func:`fit_stream` on ``N`` frames.

    Attributes:
        model: The learned :class:`USSLModel`.
        labels: ``[N, h, w]`` int64 label images of the stream, each superpixel classified by
            the nearest global label.
        local: The :class:`LocalModels`.
        graph: The :class:`GlobalGraph`.
        seconds: Wall time of the whole fit (superpixels, features, clustering, labels).
        frames_per_second: ``N / seconds``.
    """

    model: USSLModel
    labels: np.ndarray
    local: LocalModels
    graph: GlobalGraph
    seconds: float
    frames_per_second: float

    @property
    def n_labels(self) -> int:
        """Number of global labels learned."""
        return self.model.n_labels


def _window_graph(frames: Sequence[FrameSuperpixels], temporal: bool):
    """Stack a window's superpixels: features, sizes, RAG edges, node offsets."""
    offs = np.cumsum([0] + [fr.n for fr in frames])
    feats = np.concatenate([fr.features for fr in frames])
    sizes = np.concatenate([fr.sizes for fr in frames]).astype(float)
    edges = [fr.edges + offs[t] for t, fr in enumerate(frames)]
    if temporal:
        for t in range(len(frames) - 1):
            te = temporal_edges(frames[t].segments, frames[t + 1].segments)
            edges.append(te + np.array([offs[t], offs[t + 1]]))
    return feats, sizes, np.concatenate(edges).reshape(-1, 2), offs


class StreamFitter:
    """USSL fitted frame by frame with bounded memory (§9.5).

    Keeps only the superpixels of the last ``p`` frames (one window) and the local-model
    images of the last window; every completed window adds its local models (4.14)-(4.18)
    and its edges to the previous window's models (shared pixels of the shared frames).
    :meth:`finish` adds the last window (ending at the final frame, as
    :func:`window_starts`), prunes the global graph (4.19) and returns the model. The
    result is the same as clustering the whole stream at once.

    Args:
        config: :class:`USSLConfig`.
        extractor: The :class:`FeatureExtractor`.
        keep_nodes: Keep every window's node-to-model map (``LocalModels.node_model``);
            off for long streams.
        bins: Optional ``[h, w]`` int range bin of every pixel (``>= 0``; e.g. the ground
            range bins of :func:`perception.range_features.range_bins`, with the pixels off
            the ground in a bin of their own): each local model keeps its features per bin,
            and the component clustering (``config.cluster_z``) and the folding of small
            labels compare groups only at the ranges both were seen at
            (:func:`perception.ussl.ranges.range_matched`).
    """

    def __init__(
        self,
        config: USSLConfig,
        extractor: FeatureExtractor,
        keep_nodes: bool = False,
        bins: np.ndarray | None = None,
    ):
        self.config, self.extractor, self.keep_nodes = config, extractor, keep_nodes
        self.bins = None if bins is None else np.asarray(bins, dtype=np.int64)
        if self.bins is not None and (self.bins.ndim != 2 or self.bins.min() < 0):
            raise ValueError(f"bins must be [h, w] ints >= 0, got shape {self.bins.shape}")
        self._rs: list[np.ndarray] = []
        self._rc: list[np.ndarray] = []
        self.p = int(config.window)
        self.buffer: list[tuple[int, FrameSuperpixels]] = []
        self.n_frames = 0
        self.shape: tuple[int, int] | None = None
        self._next = 0
        self._starts: list[int] = []
        self._feats: list[np.ndarray] = []
        self._sizes: list[np.ndarray] = []
        self._win: list[np.ndarray] = []
        self._nodes: list[np.ndarray] = []
        self._edges: list[np.ndarray] = []
        self._weights: list[np.ndarray] = []
        self._prev_images: dict[int, np.ndarray] = {}
        self._q = 0

    def add_image(self, image: np.ndarray) -> FrameSuperpixels:
        """Cut a frame into superpixels and add it; returns its :class:`FrameSuperpixels`."""
        cfg = self.config
        sp = frame_superpixels(
            image, self.extractor, cfg.n_segments, cfg.compactness, cfg.fine_rows, cfg.fine_factor,
            cfg.fine_flat,
        )  # fmt: skip
        self.add(sp)
        return sp

    def add(self, sp: FrameSuperpixels) -> None:
        """Add the next frame's superpixels."""
        if self.shape is None:
            self.shape = sp.segments.shape
        elif sp.segments.shape != self.shape:
            raise ValueError(
                f"frame {self.n_frames} has size {sp.segments.shape}, not {self.shape}"
            )
        self.buffer.append((self.n_frames, sp))
        self.n_frames += 1
        if len(self.buffer) > self.p:
            self.buffer.pop(0)
        while self._next + self.p <= self.n_frames:
            self._window(self._next, self.p)
            self._next += self.p // 2

    def _window(self, s: int, p: int) -> None:
        frames = [sp for t, sp in self.buffer if s <= t < s + p]
        f, w, e, offs = _window_graph(frames, self.config.temporal)
        if not self._starts and hasattr(self.extractor, "calibrate"):
            self.extractor = self.extractor.calibrate(f, e)  # block scales from window 1
        cfg = self.config
        dist = getattr(self.extractor, "distance", None)
        lab, _ = agglomerate(f, w, e, cfg.slack, cfg.merge_rule, dist, cfg.merge_z)
        m = int(lab.max()) + 1
        size, mf = weighted_means(lab, w, f, m)
        k = len(self._starts)
        self._starts.append(s)
        self._feats.append(mf)
        self._sizes.append(size)
        self._win.append(np.full(m, k))
        if self.keep_nodes:
            self._nodes.append(lab + self._q)
        if self.bins is not None:
            nb = int(self.bins.max()) + 1
            rs, rc = range_sums(frames, lab, offs, self.bins, m, nb)
            self._rs.append(rs)
            self._rc.append(rc)
        images = {
            s + i: (lab + self._q)[offs[i] : offs[i + 1]][fr.segments]
            for i, fr in enumerate(frames)
        }
        self._q += m
        shared = sorted(set(self._prev_images) & set(images))
        if shared:
            a = np.concatenate([self._prev_images[t].ravel() for t in shared])
            b = np.concatenate([images[t].ravel() for t in shared])
            codes, cnt = np.unique(a * self._q + b, return_counts=True)
            self._edges.append(np.stack([codes // self._q, codes % self._q], axis=1))
            self._weights.append(cnt.astype(float))
        self._prev_images = images

    def finish(self) -> tuple[USSLModel, LocalModels, GlobalGraph]:
        """The last window, the global labels and the model."""
        n, p = self.n_frames, self.p
        if n == 0:
            raise ValueError("empty image stream")
        if n < p:
            self._window(0, n)
        elif self._starts[-1] + p < n:
            self._window(n - p, p)
        local = LocalModels(
            np.concatenate(self._feats),
            np.concatenate(self._sizes),
            np.concatenate(self._win).astype(np.int64),
            np.asarray(self._starts, dtype=np.int64),
            tuple(self._nodes),
            np.concatenate(self._rs) if self._rs else None,
            np.concatenate(self._rc) if self._rc else None,
        )
        if self._edges:
            edges = np.concatenate(self._edges).astype(np.int64)
            weights = np.concatenate(self._weights)
        else:
            edges, weights = np.zeros((0, 2), dtype=np.int64), np.zeros(0)
        graph, self.extractor = _global_graph(local, edges, weights, self.config, self.extractor)
        n_l = int(graph.label_of_model.max()) + 1
        size, feat = weighted_means(graph.label_of_model, local.sizes, local.features, n_l)
        self.buffer, self._prev_images = [], {}
        rc = None
        if local.range_counts is not None:
            rc = np.zeros((n_l, local.range_counts.shape[1]))
            np.add.at(rc, graph.label_of_model, local.range_counts)
        model = USSLModel(feat, size, self.config, self.extractor, self.bins, rc)
        return model, local, graph


def _global_graph(local: LocalModels, edges, weights, config: USSLConfig, ext):
    q = local.features.shape[0]
    comp, kept = global_labels(edges, weights, q, config.delta, local.window, config.majority)
    if config.seed_z is not None:
        within = _label_metric(ext, local, comp)
        dist = getattr(within, "distance", None)
        comp = seed_components(local.features, local.sizes, comp, config.seed_z, dist)
    by_range = None if local.range_counts is None else (local.range_sums, local.range_counts)
    steps = config.range_steps
    if config.cluster_z is not None:
        scale = _column_scale(ext, local, comp)
        comp = cluster_components(
            local.features,
            local.sizes,
            comp,
            config.cluster_z,
            scale,
            by_range=by_range if "cluster" in steps else None,
            range_gate=config.range_gate,
        )
    n_c = int(comp.max()) + 1
    size, feat = weighted_means(comp, local.sizes, local.features, n_c)
    big = size >= config.min_label_fraction * size.sum()
    if not big.any():
        big[np.argmax(size)] = True
    # fold small components into the nearest big one (by feature; with range bins, the
    # nearest comparable at the ranges both were seen at)
    plain = nearest(ext, feat, feat[big])
    target = np.flatnonzero(big)[
        fold_targets(
            ext, feat, big, comp, by_range if "fold" in steps else None, plain, config.range_gate
        )
    ]
    target[big] = np.flatnonzero(big)
    _, final = np.unique(target, return_inverse=True)
    label_of_model = final[comp].astype(np.int64)
    if config.label_z is not None:
        ext = _label_metric(ext, local, label_of_model)
        dist = getattr(ext, "distance", None)
        label_of_model = merge_labels(
            local.features, local.sizes, label_of_model, config.label_z, dist
        )
    return GlobalGraph(edges.astype(np.int64), weights, kept, comp, label_of_model), ext


def _column_scale(ext, local: LocalModels, labels: np.ndarray):
    """``[F]`` column weights of the block-scaled distance with the within-label block
    variances (:func:`_label_metric`); None (all 1) for an extractor without blocks."""
    scaled = _label_metric(ext, local, labels)
    return scaled.column_weights() if isinstance(scaled, BlockScaled) else None


def _label_metric(ext, local: LocalModels, labels: np.ndarray):
    """``ext`` as a :class:`BlockScaled` with the within-label block variances of the
    local models when it has blocks (its own block scales, if any, give way to them); else
    ``ext``."""
    if not hasattr(ext, "blocks"):
        return ext
    blocks = ext.blocks()
    v = block_variances(local.features, local.sizes, labels, blocks)
    return BlockScaled(ext, blocks, tuple(float(x) for x in v))


def fit_model(
    images: Iterable[np.ndarray],
    config: USSLConfig | None = None,
    extractor: FeatureExtractor | None = None,
) -> tuple[USSLModel, int, float]:
    """Learn the USSL model from a stream without keeping it (bounded memory, §9.5).

    Args:
        images: RGB frames ``[h, w, 3]`` uint8 of one size, any number ``N >= 1`` (a
            generator: only one window of superpixels is held at a time).
        config: :class:`USSLConfig` (default settings when None).
        extractor: The :class:`FeatureExtractor` (default: ``config.extractor()``).

    Returns:
        ``(model, N, seconds)``; label frames with :meth:`USSLModel.classify`.
    """
    cfg = USSLConfig() if config is None else config
    ext = cfg.extractor() if extractor is None else extractor
    if not isinstance(ext, FeatureExtractor):
        raise TypeError("extractor must have a dim and be callable(image, segments, n)")
    t0 = time.perf_counter()
    fitter = StreamFitter(cfg, ext)
    for img in images:
        fitter.add_image(img)
    model, _, _ = fitter.finish()
    return model, fitter.n_frames, time.perf_counter() - t0


def fit_stream(
    images: Iterable[np.ndarray],
    config: USSLConfig | None = None,
    extractor: FeatureExtractor | None = None,
) -> USSLResult:
    """Learn USSL labels from an image stream and label the stream (§9.5).

    Args:
        images: ``N >= 1`` RGB frames ``[h, w, 3]`` uint8 of one size (an iterable: frames
            are cut into superpixels as they come).
        config: :class:`USSLConfig` (default settings when None).
        extractor: The :class:`FeatureExtractor` (default: ``config.extractor()``).

    Returns:
        The :class:`USSLResult`; its ``labels`` are the nearest-global-label classification of
        every frame's superpixels.
    """
    cfg = USSLConfig() if config is None else config
    ext = cfg.extractor() if extractor is None else extractor
    if not isinstance(ext, FeatureExtractor):
        raise TypeError("extractor must have a dim and be callable(image, segments, n)")
    t0 = time.perf_counter()
    fitter = StreamFitter(cfg, ext, keep_nodes=True)
    frames = [fitter.add_image(img) for img in images]
    model, local, graph = fitter.finish()
    labels = np.stack([model.classify_superpixels(fr) for fr in frames])
    seconds = time.perf_counter() - t0
    return USSLResult(model, labels, local, graph, seconds, len(frames) / max(seconds, 1e-9))
