"""Settings and constants of the combined pipeline (§10)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from perception.classes import CLASS_NAMES, GRASS, GRAVEL, ROAD, TERRAIN_CLASSES
from perception.ussl import USSLConfig

__all__ = [
    "BETA",
    "EPSILON",
    "HIDDEN_COST",
    "MAX_RANGE",
    "MODELS",
    "SEG_EPSILONS",
    "TERRAIN_NAMES",
    "VALUES",
    "BAG_ADOPT_Z",
    "BAG_FINE_SPAN",
    "BAG_MAX_ABOVE",
    "BAG_MIN_COLOCATED",
    "BAG_MIN_PURITY",
    "BAG_USSL",
    "PipelineConfig",
    "bag_config",
    "default_config",
]

EPSILON = 0.8
SEG_EPSILONS = (0.8, 0.4, 0.2)
VALUES = (-2.0, -1.0, 0.0, 1.0)
BETA = 1.0
MAX_RANGE = 12.0
HIDDEN_COST = {ROAD: 1.0, GRASS: 4.0, GRAVEL: 40.0}
MODELS = ("rabrl", "maxent")
TERRAIN_NAMES = tuple(CLASS_NAMES[c] for c in TERRAIN_CLASSES)


@dataclass(frozen=True)
class PipelineConfig:
    """Settings of one pipeline run.

    Attributes:
        frames: Rendered frames along the drive.
        size: Image ``(width, height)``.
        ussl: USSL settings.
        map_resolution: Projection grid cell (metres).
        mdp_factor: MDP cells are ``mdp_factor x mdp_factor`` projection cells.
        beta: Demonstrator confidence.
        values: The value set ``W``.
        epsilon: RABRL's acceptable risk.
        max_unmapped: Most unmapped channels in the reward basis.
        min_purity: Evidence purity a label needs to be mapped to a terrain
            (:func:`perception.refine.refine_labels`; 0: the source's rule).
        runs: Number of planning runs.
        maxent_steps: Gradient steps of the baseline.
        alpha: CVaR level in ``(0, 1]`` of the bag path's CVaR layer (``costmap_cvar``).
        min_evidence: Evidence (trajectory states) below which a label is weak.
        adopt_within: A weak label takes the nearest terrain prototype within this
            feature distance (:func:`perception.refine.refine_labels`, step 7); None: no
            adoption (the source's rule); ``inf``: the nearest prototype.
        adopt_mapped: Whether weak labels mapped on their own evidence are adopted too
            (False: only those left unmapped, split or discarded).
        adopt_z: When set, the adoption reach is also calibrated from the data: the mean
            plus ``adopt_z`` standard deviations of the distances of the labels mapped on
            enough evidence to their own terrain's prototype (``refine_labels``'s
            ``adopt_z``): a label farther from every demonstrated terrain stays unknown.
        fine_span: When set (metres), the bag path cuts the camera's far band, the rows
            where one superpixel spans more than this range of ground
            (:func:`perception.camera.far_band`), into ``ussl.fine_factor`` times smaller
            superpixels; None: one SLIC over the frame.
        max_above: A weak label with more than this share of its pixels above the horizon
            (sky, or what stands up from the ground) is never adopted by a terrain
            prototype: it stays unknown; None: any weak label may be adopted.
        min_colocated: When set, a weak label mapped to a terrain (on its weak evidence or
            adopted) stays unmapped unless at least this share of the map ground it shares
            with labels mapped on enough evidence is shared with that terrain's
            (``refine_labels``'s step 8); None: no such test.
        adopt_ranges: When set (increasing metres: bin edges), step 7 compares a weak
            label with each terrain prototype range bin by range bin
            (:func:`perception.range_features.prototype_distance`: its mean features at a
            range against the prototype's at the same range) instead of on the labels'
            features alone; None: on the features.
        ussl_ranges: When set (increasing metres: bin edges), pass 1 gives USSL every
            pixel's ground range bin (those off the ground a bin of their own), and USSL's
            component clustering and the folding of small labels compare groups only at
            the ranges both were seen at (:class:`perception.ussl.StreamFitter`'s
            ``bins``): a label seen only near the robot cannot absorb ground seen only far
            away; None: on the groups' mean features. Tried on drives 0-50 of
            ``benchmarks/bench_perception_drives.py`` (2/4/8 and 4/8 m, with and without
            each step) and not kept: mean right 84.12-84.96 % against 85.12 %
            (``docs/rosbags.md``).
        max_match: When set (with ``adopt_ranges``), step 7 adopts a weak label only when
            it also lies within this many times the spread of the terrain's own labels at
            the ranges both were seen at (:func:`perception.range_features.prototype_match`;
            a label never seen at their range is not tested); None: no such test. Tried on
            drives 0-50 of ``benchmarks/bench_perception_drives.py`` (3-8) and not kept:
            mean right 84.84-85.38 % against 85.12 %, the gain from one drive, the worst
            terrain 0.0 % throughout (``docs/rosbags.md``).
    """

    frames: int = 80
    size: tuple[int, int] = (160, 120)
    ussl: USSLConfig = USSLConfig()
    map_resolution: float = 0.5
    mdp_factor: int = 2
    beta: float = BETA
    values: tuple[float, ...] = VALUES
    epsilon: float = EPSILON
    max_unmapped: int = 2
    min_purity: float = 0.0
    runs: int = 3
    maxent_steps: int = 150
    alpha: float = 0.1
    min_evidence: float = 0.0
    adopt_within: float | None = None
    adopt_mapped: bool = True
    adopt_z: float | None = None
    fine_span: float | None = None
    max_above: float | None = None
    min_colocated: float | None = None
    adopt_ranges: tuple[float, ...] | None = None
    ussl_ranges: tuple[float, ...] | None = None
    max_match: float | None = None

    def __post_init__(self) -> None:
        if int(self.frames) < 2:
            raise ValueError(f"frames must be >= 2, got {self.frames}")
        if len(self.size) != 2 or min(self.size) < 16:
            raise ValueError(f"size must be (width, height) >= 16 pixels, got {self.size}")
        if int(self.mdp_factor) < 1:
            raise ValueError(f"mdp_factor must be >= 1, got {self.mdp_factor}")
        if not (0.0 <= self.epsilon <= 1.0):
            raise ValueError(f"epsilon must be in [0, 1], got {self.epsilon}")
        if not (0.0 < self.alpha <= 1.0):
            raise ValueError(f"alpha must be in (0, 1], got {self.alpha}")
        if not self.min_evidence >= 0 or not (self.adopt_within is None or self.adopt_within >= 0):
            raise ValueError("min_evidence and adopt_within must be >= 0")
        if self.fine_span is not None and not (np.isfinite(self.fine_span) and self.fine_span > 0):
            raise ValueError(f"fine_span must be None or positive, got {self.fine_span}")
        if self.adopt_z is not None and not (np.isfinite(self.adopt_z) and self.adopt_z >= 0):
            raise ValueError(f"adopt_z must be None or finite and >= 0, got {self.adopt_z}")
        if self.max_above is not None and not (0.0 <= self.max_above <= 1.0):
            raise ValueError(f"max_above must be None or in [0, 1], got {self.max_above}")
        if self.min_colocated is not None and not (0.0 <= self.min_colocated <= 1.0):
            raise ValueError(f"min_colocated must be None or in [0, 1], got {self.min_colocated}")
        for name in ("adopt_ranges", "ussl_ranges"):
            r = getattr(self, name)
            if r is not None and (
                len(r) == 0 or not np.all(np.isfinite(r)) or min(r) <= 0
                or np.any(np.diff(r) <= 0)
            ):  # fmt: skip
                raise ValueError(f"{name} must be None or increasing positive metres, got {r}")
        if self.max_match is not None and not (
            np.isfinite(self.max_match) and self.max_match > 0 and self.adopt_ranges is not None
        ):
            raise ValueError(
                f"max_match must be None or > 0 with adopt_ranges, got {self.max_match}"
            )
        if int(self.max_unmapped) < 0 or int(self.runs) < 1:
            raise ValueError("max_unmapped must be >= 0 and runs >= 1")


def default_config(small: bool = False) -> PipelineConfig:
    """The default settings, or the reduced ones for tests (``small``: 24 frames, 96x72)."""
    if small:
        return PipelineConfig(
            frames=24,
            size=(96, 72),
            ussl=USSLConfig(n_segments=60, window=4),
            map_resolution=1.0,
            mdp_factor=2,
            max_unmapped=1,
            maxent_steps=60,
        )
    return PipelineConfig()


BAG_USSL = USSLConfig(
    merge_rule="history",
    majority=True,
    features="invariant",
    cluster_z=3.0,
    fine_factor=2.0,
    fine_flat=4.0,
)
"""USSL settings of the bag path: rules that one leak cannot break (§9.5, beyond the source).

Superpixels are described by features a change of exposure does not move
(``features="invariant"``, :class:`perception.ussl.features.InvariantFeatures`: rg
chromaticity, Hellinger histograms, multi-scale LBP, each block on its own scale).

Local models merge only when the pair's similarity is not significantly below either
cluster's own history (``merge_rule="history"``: no looser-of-two threshold, no slack),
local models of overlapping windows join only through edges holding the majority of the
shared pixels at both ends (``majority``), so one mixed local model cannot fuse two
terrains, and the components of that graph are grouped by their features alone: average
linkage of their prototypes, each block on its within-component scale, merges kept while
each passes the history test at 3 standard deviations (``cluster_z``,
:func:`perception.ussl.labels.cluster_components`). The second pass labels the camera's
far band (:data:`BAG_FINE_SPAN`) on flat superpixels of half the area (``fine_factor=2``,
``fine_flat=4``: a vertical step counts four horizontal ones), each among the labels of
the frame's superpixels around it. Chosen on drives 0-12 of
``benchmarks/bench_perception_drives.py`` (drives of a renderer of its own), reported on
its held-out drives 13-16 and 17-20 in ``docs/rosbags.md``. The rendered experiment keeps
the source's rules (:class:`USSLConfig` defaults), the settings its published ranking comes from."""

BAG_MIN_PURITY = 0.75
"""Evidence purity a label needs to be mapped to a terrain on the bag path (three quarters
of its demonstration evidence on one terrain); a label below it is left unmapped (unknown,
and RABRL is averse to it) instead of being painted as its largest share. Chosen on drives
0-32 of ``benchmarks/bench_perception_drives.py`` (0.67, 0.7, 0.75, 0.8), reported on its
seventh held-out set (drives 33-38) in ``docs/rosbags.md``."""


BAG_MIN_EVIDENCE = 1.0
"""Evidence below which a label is weak on the bag path: less than one trajectory state's
worth (a label beside the route that only touches a demonstration's cells)."""

BAG_ADOPT_WITHIN = float("inf")
"""No fixed bound on the distance at which a weak label left unmapped takes the nearest
terrain prototype on the bag path (:data:`BAG_ADOPT_MAPPED`: only labels whose evidence
gave no terrain); the reach is calibrated from the data (:data:`BAG_ADOPT_Z`)."""

BAG_ADOPT_Z = 5.0
"""A weak label takes the nearest terrain prototype on the bag path only when it lies as
close to it as the labels mapped on enough evidence lie to their own terrain's prototype:
within the mean plus 5 standard deviations of those distances (in the block-normalised
feature space of the USSL extractor; a drive has 8-16 such labels, and labels of the far
ground stray further than those near the robot). A label farther from every
demonstrated terrain (a terrain seen beside the route but never driven) stays unknown, and
RABRL is averse to it, instead of being painted as the nearest known terrain. Chosen on
drives 0-20 of ``benchmarks/bench_perception_drives.py`` (z = 3, 4, 5, 6), reported on
its fifth held-out set (drives 21-26) in ``docs/rosbags.md``."""

BAG_ADOPT_MAPPED = False
"""On the bag path a weak label mapped on its own evidence keeps that terrain; only weak
labels left unmapped (no evidence, evidence split or noisy) take the features' terrain."""


BAG_FINE_SPAN = 2.0
"""The bag path labels the rows where one superpixel spans more than 2 m of range (the far
ground near the horizon, :func:`perception.camera.far_band`) on flat superpixels of their
own, so a far cell is not painted by one superpixel that covers several terrains."""

BAG_MAX_ABOVE = 0.8
"""A weak label with more than 80 % of its pixels above the horizon (sky, what stands up
from the ground) is never adopted by a terrain prototype on the bag path: it stays
unknown."""

BAG_MIN_COLOCATED = 0.3
"""On the bag path the map is a second witness for a weak label mapped to a terrain (on a
trace of traversal evidence, or adopted by its features): of the ground it shares with
the labels mapped on enough evidence, at least 30 % must be shared with that terrain's,
else the label stays unmapped (unknown, and RABRL is averse to it). A band beside the route
that only touches a demonstration's cells, or a never-driven terrain that looks like a
driven one, lies where other terrains' labels lie. Chosen on drives 0-26 of
``benchmarks/bench_perception_drives.py`` (0.2, 0.3, 0.4), reported on its sixth held-out
set (drives 27-32) in ``docs/rosbags.md``."""

BAG_ADOPT_RANGES = (4.0, 8.0)
"""On the bag path step 7 compares a weak label with each terrain prototype at the range
both were seen at (0-4, 4-8 and 8 m or more from the camera; the nearest range the
prototype's labels were seen at where they were not seen at the label's): a terrain's look
drifts with range (the far band's blur and haze) about as far as between terrains, so the
far labels of a driven terrain lie nearer their own terrain's far labels than its near
ones. Chosen on drives 0-44 of ``benchmarks/bench_perception_drives.py`` (cached
intermediates: mean right 85.49 % against 84.62 %; bins 0-4 / 4+ m 85.11 %, six 2 m bins
85.49 %), reported on its ninth held-out set (drives 45-50) in ``docs/rosbags.md``."""


def bag_config(small: bool = False) -> PipelineConfig:
    """The settings of the bag path: :func:`default_config` with :data:`BAG_USSL`,
    :data:`BAG_MIN_PURITY`, :data:`BAG_MIN_EVIDENCE`, :data:`BAG_ADOPT_WITHIN`,
    :data:`BAG_ADOPT_MAPPED`, :data:`BAG_ADOPT_Z`, :data:`BAG_FINE_SPAN`,
    :data:`BAG_MAX_ABOVE`, :data:`BAG_MIN_COLOCATED` and :data:`BAG_ADOPT_RANGES` (the
    ``small`` settings for tests are left as they are)."""
    cfg = default_config(small)
    if small:
        return cfg
    return replace(
        cfg,
        ussl=BAG_USSL,
        min_purity=BAG_MIN_PURITY,
        min_evidence=BAG_MIN_EVIDENCE,
        adopt_within=BAG_ADOPT_WITHIN,
        adopt_mapped=BAG_ADOPT_MAPPED,
        adopt_z=BAG_ADOPT_Z,
        fine_span=BAG_FINE_SPAN,
        max_above=BAG_MAX_ABOVE,
        min_colocated=BAG_MIN_COLOCATED,
        adopt_ranges=BAG_ADOPT_RANGES,
    )
