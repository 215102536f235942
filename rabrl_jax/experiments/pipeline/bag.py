"""The pipeline on a ROS bag: images and poses -> USSL -> refinement -> weights, costmaps."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perception.camera import MapGrid, ground_rays, label_shares, project_stream
from perception.evidence import poses_to_cells, traversal_evidence
from rabrl_jax.experiments.pipeline.config import MODELS, SEG_EPSILONS, PipelineConfig
from rabrl_jax.experiments.pipeline.figures import figure_segmentation
from rabrl_jax.experiments.pipeline.plan_file import BagPlan, load_bag_plan
from rabrl_jax.experiments.pipeline.report import ranking, weight_rows, write_table
from rabrl_jax.experiments.pipeline.stages import (
    evidence_notes,
    fit_models,
    refine_all,
    reward_basis,
    solver_dtype,
)

__all__ = ["BagResult", "bag_grid", "run_bag"]


@dataclass(frozen=True, eq=False)
class BagResult:
    """Result of :func:`run_bag`.

    Attributes:
        channels: Names of the ``D`` reward channels.
        n_labels: USSL labels.
        refined_channels: Channels per ``epsilon``.
        counts_table: Label counts per ``epsilon``.
        frames_per_second: USSL speed.
        phi: ``[H, W, D]`` reward basis.
        seconds: Wall time.
        weights: Per model ``[D]`` weights (None without ``reward_demos``).
        entropy: ``[D]`` RABRL entropies (or None).
        weights_table: Rows of the weight table (empty without ``reward_demos``).
        ranking: One line per model.
        notes: Warnings about what the demonstrations could not decide.
    """

    channels: list[str]
    n_labels: int
    refined_channels: dict[float, int]
    counts_table: list[dict]
    frames_per_second: float
    phi: np.ndarray
    seconds: float
    weights: dict[str, np.ndarray] | None = None
    entropy: np.ndarray | None = None
    weights_table: list[dict] | None = None
    ranking: list[str] | None = None
    notes: list[str] | None = None


def bag_grid(poses: np.ndarray, resolution: float, margin: float) -> MapGrid:
    """The poses' bounding box grown by ``margin`` metres, in cells of ``resolution``."""
    lo = np.floor((poses[:, :2].min(axis=0) - margin) / resolution) * resolution
    hi = poses[:, :2].max(axis=0) + margin
    cols, rows = (int(v) for v in np.ceil((hi - lo) / resolution))
    return MapGrid(rows, cols, resolution, float(lo[0]), float(lo[1]))


def _poses_in(times: np.ndarray, poses: np.ndarray, intervals) -> list[np.ndarray]:
    return [poses[(times >= a) & (times <= b)] for a, b in intervals]


def _demo_evidence(plan: BagPlan, times, poses, grid, shares):
    names = list(plan.terrains)
    demo_cells, demo_terrains = [], []
    for j, name in enumerate(names):
        for ps in _poses_in(times, poses, plan.terrains[name]):
            if len(ps) == 0:
                raise ValueError(f"terrain {name!r}: an interval holds no frame of the bag")
            demo_cells.append(poses_to_cells(ps, grid))
            demo_terrains.append(j)
    return traversal_evidence(shares, demo_cells, demo_terrains, len(names))


def _count_rows(refinements) -> list[dict]:
    rows = []
    for eps in SEG_EPSILONS:
        r = refinements[eps]
        rows.append(
            {
                "epsilon": eps,
                "initial": r.n_labels,
                "discarded": int(r.discarded.sum()),
                "mapped": int(r.mapped.sum()),
                "unmapped": int(r.unmapped.sum()),
                "final": r.n_channels,
            }
        )
    return rows


def _learn(out, plan, times, poses, phi, grid, channels, cfg):
    """Reward learning from the ``reward_demos`` intervals, and both models' costmaps."""
    import rabrl_jax as rj
    from rabrl_jax.nav.costmap import costmap, save_costmap

    res = grid.resolution * cfg.mdp_factor
    origin = (grid.origin_x, grid.origin_y)
    mdp = rj.GridMDP(phi, None, 8, dtype=solver_dtype(), resolution=res, origin=origin)
    demos = []
    for k, ps in enumerate(_poses_in(times, poses, plan.reward_demos)):
        if len(ps) < 2:
            raise ValueError(f"reward demonstration {k}: fewer than 2 frames in its interval")
        demos.append(
            rj.Demonstration.from_poses(ps, resolution=res, origin=origin, shape=mdp.shape)
        )
    fit = fit_models(mdp, demos, cfg)
    for m in MODELS:
        cost = costmap(mdp, fit.weights(m), c_min=1.0, reference=max(cfg.values))
        save_costmap(out / f"costmap_{m}", cost, resolution=res, origin=origin)
    return fit


def run_bag(
    out_dir: str | Path,
    bag: str | Path,
    *,
    camera_yaml: str | Path,
    terrains_yaml: str | Path,
    config: PipelineConfig | None = None,
    image_topic: str | None = None,
    pose_topic: str | None = None,
    figures: bool = True,
    verbose: bool = False,
) -> BagResult:
    """The pipeline on a ROS bag: images and poses -> USSL -> refinement -> weights, costmaps.

    The bag's images are paired with its poses (:func:`perception.io.read_bag`); the camera
    (intrinsics and mounting) comes from ``camera_yaml``
    (:func:`perception.io.load_camera_yaml`), and ``terrains_yaml`` says when the drive was
    on which terrain (:func:`load_bag_plan`). The map has no obstacle layer (every cell is
    passable) and there is no ground truth, so there are no segmentation metrics and no
    expert: the outputs are the label counts per ``epsilon``, the reward channels on the map
    (``features.npz``), and with ``reward_demos`` the weights of both models and their
    costmaps (``costmap_<model>.{pgm,yaml}``, nav2 convention).
    """
    from perception.io import load_camera_yaml, read_bag
    from perception.ussl import fit_stream
    from rabrl_jax.experiments.pipeline.config import default_config

    cfg = default_config(False) if config is None else config
    out = Path(out_dir)
    t_start = time.perf_counter()

    def say(msg: str) -> None:
        if verbose:
            print(f"[{time.perf_counter() - t_start:6.1f} s] {msg}", flush=True)

    plan = load_bag_plan(terrains_yaml)
    camera = load_camera_yaml(camera_yaml)
    stream = read_bag(bag, image_topic=image_topic, pose_topic=pose_topic)
    out.mkdir(parents=True, exist_ok=True)
    h, w = stream.images.shape[1:3]
    if (camera.width, camera.height) != (w, h):
        raise ValueError(f"the camera YAML is {camera.width}x{camera.height}, the images {w}x{h}")
    times = (stream.stamps - stream.stamps[0]) / 1e9
    say(f"read {len(stream)} frames ({stream.dropped} without a pose) from {stream.image_topic}")
    seg = fit_stream(stream.images, cfg.ussl)
    labels, n_labels = seg.labels, seg.n_labels
    say(f"USSL: {n_labels} labels, {seg.frames_per_second:.1f} frames/s")
    grid = plan.grid or bag_grid(stream.poses, cfg.map_resolution, plan.max_range)
    rays = ground_rays(camera, max_range=plan.max_range)
    shares = label_shares(project_stream(labels, stream.poses, rays, grid, n_labels))
    evidence = _demo_evidence(plan, times, stream.poses, grid, shares)
    refinements = refine_all(evidence, cfg.epsilon)
    ref = refinements[cfg.epsilon]
    count_rows = _count_rows(refinements)
    phi, unmapped = reward_basis(shares, ref, cfg.mdp_factor, cfg.max_unmapped)
    names = list(plan.terrains)
    channels = [names[j] for j in ref.terrain_channels] + [f"unmapped L{m}" for m in unmapped]
    res = grid.resolution * cfg.mdp_factor
    np.savez_compressed(
        out / "features.npz",
        phi=phi,
        channels=np.asarray(channels),
        resolution=res,
        origin=np.array([grid.origin_x, grid.origin_y]),
    )
    texts = [write_table(count_rows, out / "label_counts", "Label counts per epsilon")]
    if figures:
        n = len(labels)
        picks = sorted({n // 6, n // 2, (5 * n) // 6})
        figure_segmentation(
            out / "segmentation.png",
            stream.images[picks],
            None,
            labels[picks],
            ref,
            n_labels,
            names,
        )
    fit = None
    if plan.reward_demos:
        fit = _learn(out, plan, times, stream.poses, phi, grid, channels, cfg)
        texts.insert(
            0, write_table(weight_rows(channels, fit, mean=False), out / "weights", "Weights")
        )
    seconds = time.perf_counter() - t_start
    rank = ranking(channels, fit) if fit is not None else []
    notes = evidence_notes(channels, fit) if fit is not None else []
    (out / "summary.md").write_text(
        "\n".join(
            [
                f"# Pipeline on {Path(bag).name}",
                "",
                f"{len(stream)} frames, USSL {n_labels} labels, map {phi.shape[0]}x{phi.shape[1]} "
                f"cells of {res:g} m, D = {phi.shape[-1]} ({', '.join(channels)}), {seconds:.1f} s",
                "",
            ]
            + [f"- {line}" for line in rank]
            + [f"- note: {line}" for line in notes]
            + [""]
            + texts
        )
        + "\n"
    )
    say(f"done in {seconds:.1f} s")
    return BagResult(
        channels=channels,
        n_labels=n_labels,
        refined_channels={e: refinements[e].n_channels for e in SEG_EPSILONS},
        counts_table=count_rows,
        frames_per_second=seg.frames_per_second,
        phi=phi,
        seconds=seconds,
        weights=None if fit is None else {m: fit.weights(m) for m in MODELS},
        entropy=None if fit is None else fit.entropy,
        weights_table=None if fit is None else weight_rows(channels, fit, mean=False),
        ranking=rank,
        notes=notes,
    )
