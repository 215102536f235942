"""The bag path's map stage: pass 2's label counts, label shares, evidence and refinement.

:func:`map_stage` is what :func:`rabrl_jax.experiments.pipeline.bag.run_bag` runs between
the first pass (the USSL model, the frames' poses) and the reward basis; it returns every
intermediate (:class:`BagStages`), and ``run_bag`` hands them back in its result
(``BagResult.stages``), so a diagnostic reads the pipeline's own intermediates instead of
re-running its stages. The pieces (:func:`second_pass`, :func:`demo_evidence`,
:func:`refine_stage`) are public for experiments that change one of them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from perception.camera import GroundRays, MapGrid, ground_rays, project_labels
from perception.evidence import (
    label_colocation,
    label_shares,
    poses_to_cells,
    traversal_evidence,
)
from perception.range_features import (
    RangeFeatures,
    prototype_distance,
    prototype_match,
    range_bins,
)
from rabrl_jax.experiments.pipeline.config import PipelineConfig
from rabrl_jax.experiments.pipeline.plan_file import BagPlan
from rabrl_jax.experiments.pipeline.stages import refine_all

__all__ = [
    "BagStages",
    "demo_evidence",
    "frame_mask",
    "map_stage",
    "refine_options",
    "refine_stage",
    "second_pass",
]


@dataclass(frozen=True, eq=False)
class BagStages:
    """The bag path's intermediates, as :func:`map_stage` made them.

    Attributes:
        source: The opened bag (:class:`perception.bags.BagSource`; ``source.frames()``
            streams the frames again).
        plan: The terrains YAML (:class:`BagPlan`).
        first: The first pass (``bag.FirstPass``: the USSL model, frame times and poses).
        grid: The projection grid.
        rays: The camera's ground rays within the plan's ``max_range``.
        shares: ``[M, rows, cols]`` label shares on the projection grid.
        above: ``[M]`` each label's share of pixels above the horizon (NaN: no pixel).
        evidence: ``[M, K]`` traversal evidence per label and terrain (trajectory states).
        refinements: The refinement per ``epsilon`` (the pipeline's and the table's).
        epsilon: The pipeline's ``epsilon``.
        by_range: The labels' features per range bin (with ``adopt_ranges``), or None.
    """

    source: Any
    plan: BagPlan
    first: Any
    grid: MapGrid
    rays: GroundRays
    shares: np.ndarray
    above: np.ndarray
    evidence: np.ndarray
    refinements: dict
    epsilon: float
    by_range: RangeFeatures | None = None

    @property
    def refinement(self):
        """The refinement at the pipeline's ``epsilon``."""
        return self.refinements[self.epsilon]


def frame_mask(times: np.ndarray, a: float, b: float) -> np.ndarray:
    """The frames whose time lies in ``[a, b]``."""
    return (times >= a) & (times <= b)


def second_pass(source, opts, model, rays, grid: MapGrid, picks, n_expected: int, by_range=None):
    """Pass 2: label every frame and accumulate the label counts on the map; with
    ``by_range`` (a :class:`perception.range_features.RangeFeatures`), also each label's
    ground pixels' features per range bin, into it.

    Returns:
        ``(counts [M, rows, cols], picked frames [k, h, w, 3], their labels [k, h, w],
        above [M])``: ``above`` is each label's share of its pixels whose rays do not meet
        the ground (above the horizon: sky, and what stands up from the ground; NaN for a
        label no pixel took).
    """
    n_l = model.n_labels
    counts = np.zeros((n_l, grid.rows, grid.cols), dtype=np.int64)
    sky = ~ground_rays(rays.camera).valid
    pixels, high = np.zeros(n_l), np.zeros(n_l)
    shown, shown_labels = [], []
    bins = None if by_range is None else range_bins(rays, by_range.edges)
    n = 0
    for k, fr in enumerate(source.frames(**opts.frame_args())):
        if by_range is None:
            lab = model.classify(fr.image)
        else:
            lab, seg, feats = model.label_frame(fr.image)
            by_range.add(lab, seg, feats, bins)
        counts += project_labels(lab, rays, fr.pose, grid, n_l)
        pixels += np.bincount(lab.ravel(), minlength=n_l)
        high += np.bincount(lab[sky], minlength=n_l)
        if k in picks:
            shown.append(fr.image)
            shown_labels.append(lab)
        n += 1
    if n != n_expected:
        raise ValueError(f"{source.path}: the second read gave {n} frames, the first {n_expected}")
    with np.errstate(invalid="ignore", divide="ignore"):
        above = np.where(pixels > 0, high / np.maximum(pixels, 1), np.nan)
    return counts, np.stack(shown), np.stack(shown_labels), above


def refine_options(
    cfg: PipelineConfig, model, above: np.ndarray | None = None, shares=None, by_range=None
) -> dict:
    """Keyword options of :func:`perception.refine.refine_labels` on the bag path: the
    purity test, and with ``cfg.adopt_within`` the USSL labels' features and distance;
    with ``above`` (each label's share of pixels above the horizon, :func:`second_pass`)
    and ``cfg.max_above``, labels mostly above the horizon are never adopted; with
    ``shares`` (``[M, rows, cols]``) and ``cfg.min_colocated``, the labels' co-location on
    the map tests the weak ones (step 8); with ``by_range`` (:func:`second_pass`'s range
    features) and ``cfg.adopt_ranges``, step 7 compares at each range (and with
    ``cfg.max_match`` tests the label against the terrain's own labels' spread there)."""
    opts: dict = {"min_purity": cfg.min_purity}
    if cfg.min_colocated is not None and shares is not None:
        opts.update(
            colocation=label_colocation(shares),
            min_colocated=cfg.min_colocated,
            min_evidence=cfg.min_evidence,
        )
    if cfg.adopt_within is not None:
        if above is not None and cfg.max_above is not None:
            opts["no_adopt"] = np.nan_to_num(np.asarray(above), nan=1.0) > cfg.max_above
        opts.update(
            features=model.features,
            min_evidence=cfg.min_evidence,
            adopt_within=cfg.adopt_within,
            adopt_mapped=cfg.adopt_mapped,
            adopt_z=cfg.adopt_z,
            distance=getattr(model.extractor, "distance", None),
        )
        if by_range is not None and cfg.adopt_ranges is not None:
            dist = opts["distance"] or (lambda a, b: np.sqrt(((a - b) ** 2).sum(axis=-1)))
            opts["prototype_distance"] = prototype_distance(by_range, dist, model.features)
            if cfg.max_match is not None:
                opts.update(
                    prototype_match=prototype_match(by_range, dist), max_match=cfg.max_match
                )
    return opts


def demo_evidence(plan: BagPlan, times, poses, grid: MapGrid, shares) -> np.ndarray:
    """``[M, K]`` traversal evidence (4.1) of the plan's terrain intervals on ``shares``."""
    demo_cells, demo_terrains = [], []
    for j, name in enumerate(plan.terrains):
        for a, b in plan.terrains[name]:
            demo_cells.append(poses_to_cells(poses[frame_mask(times, a, b)], grid))
            demo_terrains.append(j)
    return traversal_evidence(shares, demo_cells, demo_terrains, len(plan.terrains))


def refine_stage(cfg: PipelineConfig, model, shares, evidence, above, by_range=None) -> dict:
    """The refinements (§9.2) per ``epsilon`` with the bag path's options."""
    opts = refine_options(cfg, model, above, shares, by_range)
    return refine_all(evidence, cfg.epsilon, **opts)


def map_stage(source, opts, first, plan: BagPlan, grid: MapGrid, camera, cfg, picks=(0,)):
    """Pass 2, the label shares, the traversal evidence and the refinements.

    Args:
        source: The opened bag; ``opts`` the ``bag.BagOptions`` it is read with.
        first: The first pass (``bag.FirstPass``).
        plan, grid, camera: The terrains YAML, the projection grid, the camera.
        cfg: The pipeline's settings.
        picks: Frame indices whose images and labels are kept (for the figures; at least
            one).

    Returns:
        ``(BagStages, picked frames [k, h, w, 3], their labels [k, h, w])``.
    """
    rays = ground_rays(camera, max_range=plan.max_range)
    n, model = len(first.times), first.model
    by_range = None
    if cfg.adopt_ranges is not None and cfg.adopt_within is not None:
        by_range = RangeFeatures.empty(model.n_labels, model.features.shape[1], cfg.adopt_ranges)
    counts, shown, shown_labels, above = second_pass(
        source, opts, model, rays, grid, set(picks), n, by_range
    )
    shares = label_shares(counts)
    evidence = demo_evidence(plan, first.times, first.poses, grid, shares)
    refinements = refine_stage(cfg, model, shares, evidence, above, by_range)
    stages = BagStages(
        source, plan, first, grid, rays, shares, above, evidence, refinements, cfg.epsilon,
        by_range,
    )  # fmt: skip
    return stages, shown, shown_labels
