"""The combined pipeline, from unlabeled images to risk-averse costmaps (§9.5, 10).

Stages, one function each:

1. **Images.** A drive over the renderer's scene (grass south, gravel in the middle, road
   north, buildings; :func:`render_stream`), or a ROS bag (:mod:`perception.io`, streamed).
2. **USSL** (:mod:`perception.ussl`) learns abstract labels from the unlabeled stream and
   labels every frame.
3. **Projection** of the label images onto a map grid (``map_resolution`` metres, up to
   ``MAX_RANGE`` metres from the camera) and per-cell label shares.
4. **Traversal evidence** from the per-terrain demonstrations (the drive's runs over one
   terrain, trimmed by 1 m at each end) and **refinement** (§9.2) at ``epsilon`` 0.8
   (and 0.4, 0.2 for the segmentation table).
5. **Reward basis.** The refined channels (terrains, then unmapped labels) on the map,
   averaged into the coarser MDP grid (``mdp_resolution`` metres): ``phi [H, W, D]``.
   Unmapped labels that never reach the map are left out (their channel is zero
   everywhere, they cannot change a costmap), and at most ``max_unmapped`` unmapped
   channels are kept (the largest; the others are summed into the last one), which keeps
   ``|W|^D`` small enough for the exact posterior on a laptop.
6. **Reward learning** from three demonstrations: least-cost paths on the true terrain map
   under a hidden cost (road 1, grass 4, gravel 40) that stay on road (road to road), use
   grass when there is no other way (grass to grass across the south) and avoid gravel
   (along the grass / gravel border). Models: RABRL with the modified uniform prior and
   risk-averse weights at ``epsilon = 0.8``, and the maximum-entropy baseline (bounded to
   ``[min W, max W]``), both with ``beta = BETA`` and one step cost.
7. **Costmaps and planning** (``cost = max(W) - R_w + 1`` on the perceived map, buildings
   lethal) for 3 runs, each a start on grass and a goal on road drawn from the seed; the
   expert trajectory of a run is the least-cost path under the hidden cost on the true
   map. Modified Hausdorff distance (4.13) from the expert to each model's path, in metres:
   mean, median, best and worst over the runs.

Writes into the output folder: ``weights.{md,csv}``, ``hausdorff.{md,csv}``,
``segmentation.{md,csv}``, ``label_counts.{md,csv}``, ``summary.md``, ``segmentation.png``
and ``paths.png``. Run ``python -m rabrl_jax.experiments.pipeline --out DIR`` or ``rabrl
pipeline rendered``.

Modules: :mod:`.config` (settings), :mod:`.scene` (the rendered drive), :mod:`.stages`
(refinement, reward basis, models), :mod:`.rendered` (:func:`run`), :mod:`.plan_file` and
:mod:`.bag` (:func:`run_bag`), :mod:`.bag_map` (its map stage, whose intermediates
:func:`run_bag` returns), :mod:`.report` (tables), :mod:`.figures`.
"""

from __future__ import annotations

from rabrl_jax.experiments.pipeline.bag import BagOptions, BagResult, bag_grid, run_bag
from rabrl_jax.experiments.pipeline.config import (
    BAG_USSL,
    BETA,
    EPSILON,
    MAX_RANGE,
    MODELS,
    SEG_EPSILONS,
    TERRAIN_NAMES,
    VALUES,
    PipelineConfig,
    bag_config,
    default_config,
)
from rabrl_jax.experiments.pipeline.main import main
from rabrl_jax.experiments.pipeline.plan_file import BagPlan, load_bag_plan
from rabrl_jax.experiments.pipeline.rendered import PipelineResult, run
from rabrl_jax.experiments.pipeline.report import print_summary
from rabrl_jax.experiments.pipeline.scene import (
    RenderedStream,
    pipeline_drive,
    pipeline_scene,
    render_stream,
)
from rabrl_jax.experiments.pipeline.stages import ModelFit, evidence_notes, fit_models, reward_basis

__all__ = [
    "BAG_USSL",
    "BETA",
    "BagOptions",
    "BagPlan",
    "BagResult",
    "EPSILON",
    "MAX_RANGE",
    "MODELS",
    "ModelFit",
    "PipelineConfig",
    "PipelineResult",
    "RenderedStream",
    "SEG_EPSILONS",
    "TERRAIN_NAMES",
    "VALUES",
    "bag_config",
    "bag_grid",
    "default_config",
    "evidence_notes",
    "fit_models",
    "load_bag_plan",
    "main",
    "pipeline_drive",
    "pipeline_scene",
    "print_summary",
    "render_stream",
    "reward_basis",
    "run",
    "run_bag",
]
