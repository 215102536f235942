"""The pipeline on a ROS bag, streamed: frames -> USSL -> projection -> refinement -> weights.

Two passes over the bag keep memory bounded by one USSL window whatever the bag's length:
the first learns the USSL model (:class:`perception.ussl.StreamFitter`) and collects the
frames' poses and times; the second labels each frame with the model and adds its
projection to the map's label counts. Times (the terrains YAML, ``--start`` / ``--end``)
count from the bag's start time (§9.6).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from perception.camera import MapGrid, PinholeCamera, far_band
from rabrl_jax.experiments.pipeline.bag_map import (
    BagStages,
    frame_mask,
    map_stage,
    refine_options,
    second_pass,
)
from rabrl_jax.experiments.pipeline.config import (
    MAX_RANGE,
    MODELS,
    SEG_EPSILONS,
    PipelineConfig,
    bag_config,
)
from rabrl_jax.experiments.pipeline.costmaps import save_costmaps, unknown_cells
from rabrl_jax.experiments.pipeline.figures import figure_segmentation, figure_terrain_map
from rabrl_jax.experiments.pipeline.plan_file import BagPlan, check_poses_on_map, load_bag_plan
from rabrl_jax.experiments.pipeline.report import (
    ranking,
    weight_rows,
    write_evidence_table,
    write_table,
)
from rabrl_jax.experiments.pipeline.stages import (
    evidence_notes,
    evidence_rows,
    fit_models,
    reward_basis,
    solver_dtype,
)

__all__ = [
    "BagOptions",
    "BagResult",
    "BagStages",
    "FirstPass",
    "bag_camera",
    "bag_grid",
    "first_pass",
    "interval_rows",
    "read_stream",
    "refine_options",
    "run_bag",
    "second_pass",
]


@dataclass(frozen=True)
class BagOptions:
    """How to read the bag.

    Attributes:
        image_topic, pose_topic, camera_info_topic: Topics (None: chosen as
            :func:`perception.bags.open_bag` does).
        tf: ``"WORLD:ROBOT"`` TF frames for the poses (None: TF only without a pose topic).
        every: Keep every ``every``-th image.
        max_frames: Stop after this many frames.
        start, end: Read only ``[start, end]`` seconds from the bag's start.
        salvage: Read the readable part of a damaged recording.
        max_gap: Largest time (s) between a frame and the nearest pose sample.
    """

    image_topic: str | None = None
    pose_topic: str | None = None
    camera_info_topic: str | None = None
    tf: str | None = None
    every: int = 1
    max_frames: int | None = None
    start: float | None = None
    end: float | None = None
    salvage: bool = False
    max_gap: float = 0.2

    def __post_init__(self) -> None:
        if int(self.every) < 1:
            raise ValueError(f"--every must be at least 1, got {self.every}")
        if self.max_frames is not None and int(self.max_frames) < 2:
            raise ValueError(f"--max-frames must be at least 2, got {self.max_frames}")
        if self.start is not None and self.end is not None and not self.end > self.start:
            raise ValueError(f"--end ({self.end}) must be after --start ({self.start})")
        if self.start is not None and self.start < 0:
            raise ValueError(f"--start must be >= 0 s, got {self.start}")

    def frame_args(self) -> dict:
        """Keyword arguments of :meth:`perception.bags.BagSource.frames`."""
        return {
            "every": self.every,
            "max_frames": self.max_frames,
            "start": self.start,
            "end": self.end,
        }


@dataclass(frozen=True, eq=False)
class FirstPass:
    """What the first pass over the bag learned.

    Attributes:
        model: The USSL model.
        times: ``[N]`` frame times (s from the bag's start).
        poses: ``[N, 3]`` frame poses.
        size: Image ``(width, height)``.
        counts: The reader's tally (messages in the window, skipped, without a pose).
        seconds: Time of the pass.
    """

    model: object
    times: np.ndarray
    poses: np.ndarray
    size: tuple[int, int]
    counts: object
    seconds: float


@dataclass(frozen=True, eq=False)
class BagResult:
    """Result of :func:`run_bag`.

    Attributes:
        channels: Names of the ``D`` reward channels.
        n_labels: USSL labels.
        refined_channels: Channels per ``epsilon``.
        counts_table: Label counts per ``epsilon``.
        evidence_table: Per label with evidence: its evidence share per terrain, purity,
            entropy and what the refinement did with it (:func:`evidence_rows`).
        intervals_table: Frames of every terrain and reward interval.
        frames: Frames used; ``frames_without_pose`` dropped for want of a pose.
        pose_source: Where the poses came from (a topic or a TF chain).
        image_topic: The image topic; ``camera_info_topic`` its ``CameraInfo`` (or None).
        frames_per_second: Frames per second of both passes together.
        phi: ``[H, W, D]`` reward basis.
        unknown: ``[H, W]`` cells the camera never saw (all-zero features).
        seconds: Wall time.
        weights: Per model ``[D]`` weights (None without ``reward_demos``).
        entropy: ``[D]`` RABRL entropies (or None).
        weights_table: Rows of the weight table (None without ``reward_demos``).
        ranking: One line per model.
        notes: Plain-language warnings (frames dropped, too little evidence).
        stages: The intermediates (:class:`BagStages`: the model, label shares, evidence,
            refinements) the result was made from.
    """

    channels: list[str]
    n_labels: int
    refined_channels: dict[float, int]
    counts_table: list[dict]
    evidence_table: list[dict]
    intervals_table: list[dict]
    frames: int
    frames_without_pose: int
    pose_source: str
    image_topic: str
    camera_info_topic: str | None
    frames_per_second: float
    phi: np.ndarray
    unknown: np.ndarray
    seconds: float
    weights: dict[str, np.ndarray] | None = None
    entropy: np.ndarray | None = None
    weights_table: list[dict] | None = None
    ranking: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    stages: BagStages | None = None


def bag_grid(poses: np.ndarray, resolution: float, margin: float) -> MapGrid:
    """The poses' bounding box grown by ``margin`` metres, in cells of ``resolution``."""
    lo = np.floor((poses[:, :2].min(axis=0) - margin) / resolution) * resolution
    hi = poses[:, :2].max(axis=0) + margin
    cols, rows = (int(v) for v in np.ceil((hi - lo) / resolution))
    return MapGrid(rows, cols, resolution, float(lo[0]), float(lo[1]))


def bag_camera(camera_yaml: str | Path | None, source) -> PinholeCamera:
    """The camera: the YAML's intrinsics and mounting, or the bag's ``CameraInfo``
    intrinsics with the YAML's mounting; the image size must match the bag's."""
    from perception.io import load_camera_yaml

    if camera_yaml is None:
        raise ValueError("a bag needs --camera CAMERA.yaml (at least the camera's mounting)")
    return load_camera_yaml(camera_yaml, intrinsics=source.camera)


def first_pass(source, opts: BagOptions, cfg: PipelineConfig, say, camera=None) -> FirstPass:
    """Pass 1: the USSL model from the stream, and every frame's time and pose (with
    ``cfg.ussl_ranges``, USSL compares at each range of the ``camera``'s ground)."""
    from perception.bags import FrameCounts
    from perception.ussl import StreamFitter

    t0 = time.perf_counter()
    fitter = StreamFitter(cfg.ussl, cfg.ussl.extractor(), bins=ussl_bins(camera, cfg))
    counts = FrameCounts()
    times, poses, size = [], [], None
    for fr in source.frames(counts=counts, **opts.frame_args()):
        fitter.add_image(fr.image)
        times.append(fr.time)
        poses.append(fr.pose)
        size = (fr.image.shape[1], fr.image.shape[0])
        if len(times) % 200 == 0:
            say(f"pass 1: {len(times)} frames")
    if len(times) < 2:
        span = f"{source.pose_span[0]:.1f}-{source.pose_span[1]:.1f} s"
        raise ValueError(
            f"{source.path}: {len(times)} frame(s) with a pose on {source.image_topic} "
            f"({counts.in_window} images in the time window, {counts.no_pose} without a pose "
            f"within {opts.max_gap} s; poses from {source.pose_source} cover {span} from "
            "the bag's start)"
        )
    model, _, _ = fitter.finish()
    return FirstPass(
        model, np.asarray(times), np.stack(poses), size, counts, time.perf_counter() - t0
    )


def ussl_bins(camera, cfg: PipelineConfig):
    """``[h, w]`` range bin of every pixel for USSL (:func:`perception.range_features.range_bins`
    at ``cfg.ussl_ranges``; pixels off the ground the last bin), or None without
    ``ussl_ranges``."""
    if cfg.ussl_ranges is None:
        return None
    if camera is None:
        raise ValueError("ussl_ranges needs the camera")
    from perception.camera import ground_rays
    from perception.range_features import range_bins

    b = range_bins(ground_rays(camera), cfg.ussl_ranges)
    return np.where(b < 0, len(cfg.ussl_ranges) + 1, b)


def interval_rows(plan: BagPlan, times: np.ndarray) -> list[dict]:
    """Frames of every terrain and reward-demonstration interval (times from the bag's start).

    Raises:
        ValueError: Naming an interval that holds no frame (or fewer than 2 for a reward
            demonstration), with the time span the frames cover.
    """
    rows = []
    span = f"the frames with a pose cover {times.min():.1f}-{times.max():.1f} s"
    for name, ivs in plan.terrains.items():
        for a, b in ivs:
            n = int(frame_mask(times, a, b).sum())
            if n == 0:
                raise ValueError(
                    f"terrain {name!r}: interval [{a:g}, {b:g}] s holds no frame ({span} from "
                    "the bag's start)"
                )
            rows.append({"interval": f"terrain {name}", "start_s": a, "end_s": b, "frames": n})
    for k, (a, b) in enumerate(plan.reward_demos):
        n = int(frame_mask(times, a, b).sum())
        if n < 2:
            raise ValueError(
                f"reward demonstration {k}: interval [{a:g}, {b:g}] s holds {n} frame(s), "
                f"needs 2 ({span} from the bag's start)"
            )
        rows.append({"interval": f"reward demo {k}", "start_s": a, "end_s": b, "frames": n})
    return rows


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


def _learn(out, plan, fp: FirstPass, phi, grid, cfg):
    """Reward learning from the ``reward_demos`` intervals, and both models' costmaps."""
    import rabrl_jax as rj

    res = grid.resolution * cfg.mdp_factor
    origin = (grid.origin_x, grid.origin_y)
    mdp = rj.GridMDP(phi, None, 8, dtype=solver_dtype(), resolution=res, origin=origin)
    demos = [
        rj.Demonstration.from_poses(
            fp.poses[frame_mask(fp.times, a, b)], resolution=res, origin=origin, shape=mdp.shape
        )
        for a, b in plan.reward_demos
    ]
    fit = fit_models(mdp, demos, cfg)
    unknown = unknown_cells(mdp)
    save_costmaps(out, mdp, fit, cfg, unknown, origin)
    return fit


def _check_terrains(ref, names: list[str], grey: bool) -> None:
    got = [names[j] for j in ref.terrain_channels]
    if len(got) >= 2 or len(names) < 2:
        return
    why = (
        " The images are grey (mono): USSL has no colour to tell terrains apart, only "
        "brightness and texture, and here they were not enough."
        if grey
        else ""
    )
    which = f"only {got[0]}" if got else "none"
    raise ValueError(
        f"the labels USSL learned do not separate the terrains: {which} of {names} got "
        f"labels of its own, so there is nothing to rank.{why} Give longer "
        "terrain intervals (more frames on each terrain) or use a colour camera"
    )


def run_bag(
    out_dir: str | Path,
    bag: str | Path,
    *,
    camera_yaml: str | Path | None,
    terrains_yaml: str | Path,
    config: PipelineConfig | None = None,
    options: BagOptions | None = None,
    figures: bool = True,
    verbose: bool = False,
) -> BagResult:
    """The pipeline on a ROS bag: frames -> USSL -> refinement -> weights, costmaps.

    The camera (mounting, and intrinsics unless the bag's ``CameraInfo`` gives them) comes
    from ``camera_yaml`` (:func:`perception.io.load_camera_yaml`), and ``terrains_yaml``
    says when the drive was on which terrain (:func:`load_bag_plan`; seconds from the
    bag's start). The map has no obstacle layer and there is no ground truth: the outputs
    are the frames per interval, the label counts per ``epsilon``, the reward channels on
    the map (``features.npz``), and with ``reward_demos`` the weights of both models and
    their costmaps (``costmap_<model>.{pgm,yaml}``, nav2 convention; cells the camera never
    saw are unknown, 255), with the posterior's risk layers ``costmap_cvar`` (each cell's
    ``CVaR_alpha`` cost, ``alpha = config.alpha``) and ``costmap_uncertainty`` (the entropy
    of each cell's cost) beside them (:func:`rabrl_jax.save_risk_layers`). The result's
    ``stages`` holds the intermediates (:func:`.bag_map.map_stage`).
    """
    cfg = bag_config(False) if config is None else config
    opts = BagOptions() if options is None else options
    out = Path(out_dir)
    t_start = time.perf_counter()

    def say(msg: str) -> None:
        if verbose:
            print(f"[{time.perf_counter() - t_start:6.1f} s] {msg}", file=sys.stderr, flush=True)

    plan = load_bag_plan(terrains_yaml)
    src, camera, fp = read_stream(bag, camera_yaml, opts, cfg, say, plan.max_range)
    iv_rows = interval_rows(plan, fp.times)
    check_poses_on_map(plan, fp.poses, terrains_yaml)
    grid = plan.grid or bag_grid(fp.poses, cfg.map_resolution, plan.max_range)
    n = len(fp.times)
    picks = sorted({n // 6, n // 2, (5 * n) // 6})
    stages, shown, shown_labels = map_stage(src, opts, fp, plan, grid, camera, cfg, picks)
    say(f"pass 2: labelled and projected {n} frames onto a {grid.rows}x{grid.cols} grid")
    refinements, ref, names = stages.refinements, stages.refinement, list(plan.terrains)
    _check_terrains(ref, names, src.grey)
    phi, unmapped = reward_basis(stages.shares, ref, cfg.mdp_factor, cfg.max_unmapped)
    channels = [names[j] for j in ref.terrain_channels] + [f"unmapped L{m}" for m in unmapped]
    out.mkdir(parents=True, exist_ok=True)
    unknown = _save_features(out, phi, channels, grid, cfg)
    if figures:
        figure_segmentation(
            out / "segmentation.png", shown, None, shown_labels, ref, fp.model.n_labels, names
        )
        _figure_map(out / "terrain_map.png", phi, channels, plan, fp, grid, cfg)
    fit = _learn(out, plan, fp, phi, grid, cfg) if plan.reward_demos else None
    notes = _notes(ref, cfg, fp.counts, opts, src)
    res = BagResult(
        channels=channels,
        n_labels=fp.model.n_labels,
        refined_channels={e: refinements[e].n_channels for e in SEG_EPSILONS},
        counts_table=_count_rows(refinements),
        evidence_table=evidence_rows(ref, names),
        intervals_table=iv_rows,
        frames=n,
        frames_without_pose=fp.counts.no_pose,
        pose_source=src.pose_source,
        image_topic=src.image_topic,
        camera_info_topic=src.camera_info_topic,
        frames_per_second=2 * n / max(time.perf_counter() - t_start, 1e-9),
        phi=phi,
        unknown=unknown,
        seconds=time.perf_counter() - t_start,
        weights=None if fit is None else {m: fit.weights(m) for m in MODELS},
        entropy=None if fit is None else fit.entropy,
        weights_table=None if fit is None else weight_rows(channels, fit, mean=False),
        ranking=ranking(channels, fit) if fit is not None else [],
        notes=notes + (evidence_notes(channels, fit) if fit is not None else []),
        stages=stages,
    )
    _write_bag_tables(out, res, Path(bag).name, src, fp, cfg)
    say(f"done in {res.seconds:.1f} s")
    return res


def read_stream(
    bag, camera_yaml, opts: BagOptions, cfg: PipelineConfig, say, max_range: float = MAX_RANGE
):
    """Open the bag, the camera, and run the first pass; returns ``(source, camera, pass)``.

    The labels are learned on the frames' superpixels; with ``cfg.fine_span`` the model
    then labels the camera's far band (:func:`perception.camera.far_band` within
    ``max_range``) on finer superpixels (``USSLConfig.fine_rows``), each taking its nearest
    label, so a far cell is not painted by one superpixel that spans several terrains."""
    from perception.bags import open_bag

    src = open_bag(
        bag,
        opts.image_topic,
        opts.pose_topic,
        opts.camera_info_topic,
        opts.tf,
        opts.max_gap,
        opts.salvage,
    )
    camera = bag_camera(camera_yaml, src)
    say(
        f"{src.image_topic} ({src.image_count} images, {src.encoding}), camera info "
        f"{src.camera_info_topic or '(none; intrinsics from the YAML)'}, poses from "
        f"{src.pose_source}" + (" [salvaged from a damaged recording]" if src.salvaged else "")
    )
    fp = first_pass(src, opts, cfg, say, camera)
    if cfg.fine_span is not None:
        band = far_band(camera, max_range, cfg.ussl.n_segments, cfg.fine_span)
        fp = replace(fp, model=replace(fp.model, config=replace(fp.model.config, fine_rows=band)))
    if (camera.width, camera.height) != fp.size:
        raise ValueError(
            f"the camera is {camera.width}x{camera.height}, the images {fp.size[0]}x{fp.size[1]}"
        )
    c = fp.counts
    say(
        f"pass 1: {len(fp.times)} frames ({c.no_pose} without a pose, {c.skipped} skipped by "
        f"--every), USSL {fp.model.n_labels} labels, {len(fp.times) / max(fp.seconds, 1e-9):.1f}"
        " frames/s"
    )
    return src, camera, fp


def _notes(ref, cfg: PipelineConfig, c, opts: BagOptions, src) -> list[str]:
    """The summary's notes on the refinement (split, adopted, remote, disputed labels) and on
    frames left out for want of a pose."""
    says = (
        (
            ref.doubtful,
            "have demonstration evidence split between terrains (purity below "
            f"{100 * ref.min_purity:.0f} %): left unmapped, see label_evidence.md",
        ),
        (
            ref.adopted,
            f"had less demonstration evidence than {cfg.min_evidence:g} trajectory state(s) "
            "and took the terrain of the nearest terrain prototype in feature space (see "
            "label_evidence.md)",
        ),
        (
            ref.remote,
            "had too little demonstration evidence and lie farther from every demonstrated "
            "terrain's prototype than that terrain's own labels do (reach "
            f"{ref.adopt_reach:.2f}): not adopted by any terrain (unknown without evidence; a "
            "terrain no interval drives on, RABRL is averse to it)",
        ),
        (
            ref.disputed,
            "had too little demonstration evidence and share the map's ground mostly with "
            "other terrains' labels than their own: left unmapped",
        ),
    )
    notes = []
    for mask, say in says:  # a mask is None where its step did not run
        names = [] if mask is None else [f"L{m}" for m in np.flatnonzero(mask)]
        if names:
            notes.append(f"labels {', '.join(names)} {say}")
    if c.no_pose:
        notes.append(
            f"{c.no_pose} frames had no pose within {opts.max_gap} s and were left out "
            f"(poses from {src.pose_source} cover {src.pose_span[0]:.1f}-"
            f"{src.pose_span[1]:.1f} s from the bag's start)"
        )
    return notes


def _figure_map(path: Path, phi, channels, plan: BagPlan, fp: FirstPass, grid, cfg) -> None:
    """``terrain_map.png``: the refined channels on the map with the track and intervals."""
    xy = fp.poses[:, :2]
    intervals = [
        (name, xy[frame_mask(fp.times, a, b)])
        for name in plan.terrains
        for a, b in plan.terrains[name]
    ]
    origin = (grid.origin_x, grid.origin_y)
    res = grid.resolution * cfg.mdp_factor
    figure_terrain_map(path, phi, channels, list(plan.terrains), res, origin, xy, intervals)


def _save_features(out: Path, phi, channels, grid: MapGrid, cfg: PipelineConfig) -> np.ndarray:
    unknown = ~np.any(phi != 0, axis=-1)
    np.savez_compressed(
        out / "features.npz",
        phi=phi,
        channels=np.asarray(channels),
        resolution=grid.resolution * cfg.mdp_factor,
        origin=np.array([grid.origin_x, grid.origin_y]),
        unknown=unknown,
    )
    return unknown


def _write_bag_tables(out: Path, res: BagResult, name: str, src, fp, cfg) -> None:
    texts = [
        write_table(
            res.intervals_table, out / "intervals", "Frames per interval (s from the bag's start)"
        ),
        write_table(res.counts_table, out / "label_counts", "Label counts per epsilon"),
    ]
    texts += write_evidence_table(res.evidence_table, out)
    if res.weights_table:
        texts.insert(0, write_table(res.weights_table, out / "weights", "Weights per model"))
    phi = res.phi
    head = (
        f"{res.frames} frames of {src.image_topic} ({fp.size[0]}x{fp.size[1]}, {src.encoding}), "
        f"poses from {src.pose_source}, USSL {res.n_labels} labels, map "
        f"{phi.shape[0]}x{phi.shape[1]} cells of {cfg.map_resolution * cfg.mdp_factor:g} m "
        f"({int(res.unknown.sum())} never seen), D = {phi.shape[-1]} "
        f"({', '.join(res.channels)}), {res.seconds:.1f} s"
    )
    lines = [f"# Pipeline on {name}", "", head, ""]
    lines += [f"- {line}" for line in res.ranking] + [f"- note: {line}" for line in res.notes]
    (out / "summary.md").write_text("\n".join(lines + [""] + texts) + "\n")
