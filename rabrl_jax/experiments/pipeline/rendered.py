"""The pipeline on the rendered drive, with ground truth and an expert (§10).

Stages: frames (:func:`~rabrl_jax.experiments.pipeline.scene.render_stream`) -> USSL ->
projection -> refinement (:func:`perceive`) -> segmentation metrics
(:func:`segmentation_rows`) -> reward basis and MDP (:func:`build_mdp`) -> RABRL / maxent
(:func:`~rabrl_jax.experiments.pipeline.stages.fit_models`) -> costmaps and plans
(:func:`plan_runs`) -> tables and figures (:func:`write_outputs`).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from perception.camera import ground_rays, project_stream
from perception.classes import CLASS_NAMES, N_CLASSES, TERRAIN_CLASSES
from perception.evidence import label_shares, traversal_evidence
from perception.metrics import segmentation_metrics
from perception.refine import Refinement, refine_label_image
from perception.ussl import USSLResult, fit_stream
from rabrl_jax.experiments.pipeline.config import (
    MAX_RANGE,
    MODELS,
    SEG_EPSILONS,
    TERRAIN_NAMES,
    PipelineConfig,
    default_config,
)
from rabrl_jax.experiments.pipeline.figures import figure_paths, figure_segmentation
from rabrl_jax.experiments.pipeline.report import (
    fmt,
    ranking,
    weight_rows,
    write_evidence_table,
    write_table,
)
from rabrl_jax.experiments.pipeline.scene import (
    RenderedStream,
    hidden_cost,
    planning_runs,
    render_stream,
    reward_demonstrations,
    true_terrain,
)
from rabrl_jax.experiments.pipeline.stages import (
    ModelFit,
    evidence_notes,
    evidence_rows,
    fit_models,
    label_classes,
    refine_all,
    reward_basis,
    solver_dtype,
)

__all__ = [
    "Perception",
    "write_figures",
    "write_tables",
    "PipelineResult",
    "Plans",
    "build_mdp",
    "perceive",
    "plan_runs",
    "run",
    "segmentation_rows",
]


@dataclass(frozen=True, eq=False)
class Perception:
    """USSL, projection and refinement of the rendered stream (stages 2-4).

    Attributes:
        ussl: The USSL fit (labels ``[N, h, w]``).
        shares: ``[M, rows, cols]`` label shares on the projection grid.
        refinements: Refinement per ``epsilon``.
        before: Segmentation metrics of the USSL labels.
    """

    ussl: USSLResult
    shares: np.ndarray
    refinements: dict[float, Refinement]
    before: object


@dataclass(frozen=True, eq=False)
class Plans:
    """Planning runs (stage 7): expert and per-model paths and distances."""

    runs: list
    experts: list[np.ndarray]
    paths: dict[str, list[np.ndarray]]
    hausdorff: dict[str, np.ndarray]


@dataclass(frozen=True, eq=False)
class PipelineResult:
    """Result of :func:`run`.

    Attributes:
        weights: Per model, ``[D]`` weights.
        channels: Names of the ``D`` reward channels.
        entropy: ``[D]`` RABRL marginal entropies.
        hausdorff: Per model, ``[runs]`` modified Hausdorff distances (m).
        weights_table, hausdorff_table, segmentation_table, counts_table: Table rows.
        ranking: One line per model (terrain order).
        notes: Warnings about what the demonstrations could not decide.
        n_labels: USSL labels.
        refined_channels: Channels per ``epsilon``.
        frames_per_second: USSL speed.
        seconds: Wall time of the run.
        paths: Per model, the planned paths (cells).
        experts: The expert paths (cells).
        evidence_table: Per label with evidence: its evidence share per terrain, purity,
            entropy and what the refinement did with it (:func:`evidence_rows`).
    """

    weights: dict[str, np.ndarray]
    channels: list[str]
    entropy: np.ndarray
    hausdorff: dict[str, np.ndarray]
    weights_table: list[dict]
    hausdorff_table: list[dict]
    segmentation_table: list[dict]
    counts_table: list[dict]
    ranking: list[str]
    notes: list[str]
    n_labels: int
    refined_channels: dict[float, int]
    frames_per_second: float
    seconds: float
    paths: dict[str, list[np.ndarray]]
    experts: list[np.ndarray]
    evidence_table: list[dict] = field(default_factory=list)


def perceive(stream: RenderedStream, cfg: PipelineConfig) -> Perception:
    """USSL on the frames, projection onto the map, traversal evidence, refinement."""
    seg = fit_stream(stream.rgb, cfg.ussl)
    rays = ground_rays(stream.camera, max_range=MAX_RANGE)
    counts = project_stream(seg.labels, stream.frame_poses, rays, stream.grid, seg.n_labels)
    shares = label_shares(counts)
    evidence = traversal_evidence(
        shares, stream.demo_cells, stream.demo_terrains, len(TERRAIN_CLASSES)
    )
    before = segmentation_metrics(stream.gt, seg.labels, N_CLASSES, seg.n_labels)
    refinements = refine_all(
        evidence,
        cfg.epsilon,
        reverse=True,
        label_classes=label_classes(before.joint),
        class_names=CLASS_NAMES,
    )
    return Perception(seg, shares, refinements, before)


def segmentation_rows(gt: np.ndarray, per: Perception) -> list[dict]:
    """Segmentation metrics of the USSL labels and of the refined labels per ``epsilon``."""

    def row(name, m, n_lab, coverage):
        r = {"model": name, "labels": n_lab}
        for c in TERRAIN_CLASSES + (3, 4):
            r[f"acc_{CLASS_NAMES[c]}"] = fmt(float(m.accuracy[c]))
        return r | {
            "mean_acc": fmt(m.mean_accuracy),
            "H(S|T)": fmt(m.over_entropy),
            "H(T|S)": fmt(m.under_entropy),
            "pixels_kept": fmt(coverage),
        }

    labels = per.ussl.labels
    rows = [row("USSL (original)", per.before, per.ussl.n_labels, 1.0)]
    for eps in SEG_EPSILONS:
        r = per.refinements[eps]
        ch = np.stack([refine_label_image(lab, r) for lab in labels])
        m = segmentation_metrics(gt, ch, N_CLASSES, max(r.n_channels, 1))
        rows.append(row(f"refined eps={eps:g}", m, r.n_channels, float((ch >= 0).mean())))
    return rows


def build_mdp(stream: RenderedStream, per: Perception, cfg: PipelineConfig):
    """Reward basis on the MDP grid, the true terrain and the MDP (stage 5).

    Returns:
        ``(mdp, phi, channels, terrain, passable)``.
    """
    import rabrl_jax as rj

    ref = per.refinements[cfg.epsilon]
    phi, unmapped = reward_basis(per.shares, ref, cfg.mdp_factor, cfg.max_unmapped)
    channels = [TERRAIN_NAMES[j] for j in ref.terrain_channels] + [
        f"unmapped L{m}" for m in unmapped
    ]
    res = cfg.map_resolution * cfg.mdp_factor
    terrain, passable = true_terrain(
        stream.scene, phi.shape[:2], res / stream.scene.grid.resolution
    )
    mdp = rj.GridMDP(phi, passable, 8, dtype=solver_dtype(), resolution=res)
    return mdp, phi, channels, terrain, passable


def plan_runs(mdp, fit: ModelFit, hcost, terrain, passable, cfg: PipelineConfig, seed: int):
    """Costmaps of both models, plans of every run and their distance to the expert."""
    from rabrl_jax.nav.costmap import costmap
    from rabrl_jax.nav.metrics import modified_hausdorff
    from rabrl_jax.nav.planning import plan

    res = cfg.map_resolution * cfg.mdp_factor
    runs = planning_runs(terrain, passable, cfg.runs, seed)
    experts = [plan(hcost, s, g) for s, g in runs]
    paths = {m: [] for m in MODELS}
    mhd = {m: [] for m in MODELS}
    for m in MODELS:
        cost = costmap(mdp, fit.weights(m), c_min=1.0, reference=max(cfg.values))
        for (s, g), ex in zip(runs, experts, strict=True):
            p = plan(cost, s, g)
            paths[m].append(p)
            mhd[m].append(modified_hausdorff(ex, p, res))
    return Plans(runs, experts, paths, {m: np.asarray(v) for m, v in mhd.items()})


def hausdorff_rows(plans: Plans) -> list[dict]:
    """Mean, median, best and worst distance per model."""
    rows = []
    for m in MODELS:
        v = plans.hausdorff[m]
        rows.append(
            {
                "model": m,
                "mean_m": fmt(float(v.mean())),
                "median_m": fmt(float(np.median(v))),
                "best_m": fmt(float(v.min())),
                "worst_m": fmt(float(v.max())),
                "runs": ", ".join(f"{x:.2f}" for x in v),
            }
        )
    return rows


def _summary_head(cfg, per, mdp, fit, seed, seconds) -> str:
    seg = per.ussl
    return (
        f"{len(seg.labels)} frames at {cfg.size[0]}x{cfg.size[1]}, USSL {seg.n_labels} labels "
        f"({seg.frames_per_second:.1f} frames/s), map {mdp.shape[0]}x{mdp.shape[1]} cells of "
        f"{cfg.map_resolution * cfg.mdp_factor:g} m, D = {mdp.num_features}, beta "
        f"{cfg.beta:g}, epsilon {cfg.epsilon:g}, W = {list(cfg.values)}, step cost "
        f"{fit.step_cost:.3f}, seed {seed}, {seconds:.1f} s"
    )


def run(
    out_dir: str | Path,
    config: PipelineConfig | None = None,
    *,
    small: bool = False,
    seed: int = 0,
    figures: bool = True,
    verbose: bool = False,
) -> PipelineResult:
    """Run the whole pipeline on the rendered drive and write its tables and figures.

    Args:
        out_dir: Output folder (created).
        config: Settings (default: :func:`default_config` of ``small``).
        small: The reduced settings (ignored when ``config`` is given).
        seed: Seed of the planning runs' start and goal cells.
        figures: Write the PNG figures.
        verbose: Print progress notes on stderr.

    Returns:
        The :class:`PipelineResult`.
    """
    import rabrl_jax as rj

    cfg = default_config(small) if config is None else config
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()

    def say(msg: str) -> None:
        if verbose:
            print(f"[{time.perf_counter() - t_start:6.1f} s] {msg}", file=sys.stderr, flush=True)

    stream = render_stream(cfg)
    say(f"rendered {len(stream.rgb)} frames at {cfg.size[0]}x{cfg.size[1]}")
    per = perceive(stream, cfg)
    seg = per.ussl
    say(
        f"USSL: {seg.n_labels} labels from {len(seg.local.sizes)} local models, "
        f"{seg.frames_per_second:.1f} frames/s; refinement: "
        + ", ".join(f"eps {e:g}: {per.refinements[e].n_channels} channels" for e in SEG_EPSILONS)
    )
    mdp, phi, channels, terrain, passable = build_mdp(stream, per, cfg)
    hcost = hidden_cost(terrain, passable)
    demo_cells = reward_demonstrations(hcost, cfg.map_resolution * cfg.mdp_factor)
    demos = [rj.Demonstration(c) for c in demo_cells]
    say(
        f"MDP {mdp.shape[0]}x{mdp.shape[1]}, D = {mdp.num_features} ({', '.join(channels)}), "
        f"{len(demos)} demonstrations of {[len(d) for d in demos]} cells"
    )
    fit = fit_models(mdp, demos, cfg)
    say(
        f"posterior over {fit.space_size} weight vectors in {fit.posterior_seconds:.1f} s, "
        f"maxent in {fit.maxent_seconds:.1f} s"
    )
    plans = plan_runs(mdp, fit, hcost, terrain, passable, cfg, seed)
    if figures:
        write_figures(out, stream, per, cfg, (terrain, passable, phi, channels), plans, demo_cells)
    res = PipelineResult(
        weights={m: fit.weights(m) for m in MODELS},
        channels=channels,
        entropy=fit.entropy,
        hausdorff=plans.hausdorff,
        weights_table=weight_rows(channels, fit),
        hausdorff_table=hausdorff_rows(plans),
        segmentation_table=segmentation_rows(stream.gt, per),
        counts_table=[
            {"epsilon": e} | row for e in SEG_EPSILONS for row in per.refinements[e].counts.rows()
        ],
        ranking=ranking(channels, fit),
        notes=evidence_notes(channels, fit),
        n_labels=seg.n_labels,
        refined_channels={e: per.refinements[e].n_channels for e in SEG_EPSILONS},
        frames_per_second=seg.frames_per_second,
        seconds=time.perf_counter() - t_start,
        paths=plans.paths,
        experts=plans.experts,
        evidence_table=evidence_rows(per.refinements[cfg.epsilon], TERRAIN_NAMES),
    )
    write_tables(out, res, _summary_head(cfg, per, mdp, fit, seed, res.seconds))
    say(f"done in {res.seconds:.1f} s")
    return res


def write_figures(out: Path, stream, per: Perception, cfg, maps, plans: Plans, demo_cells):
    """``segmentation.png`` (three frames) and ``paths.png``; ``maps`` is ``(terrain,
    passable, phi, channels)``."""
    seg = per.ussl
    n = len(seg.labels)
    picks = sorted({n // 6, n // 2, (5 * n) // 6})
    figure_segmentation(
        out / "segmentation.png",
        stream.rgb[picks],
        stream.gt[picks],
        seg.labels[picks],
        per.refinements[cfg.epsilon],
        seg.n_labels,
    )
    terrain, passable, phi, channels = maps
    figure_paths(
        out / "paths.png",
        terrain,
        passable,
        phi,
        channels,
        plans.runs,
        plans.paths,
        plans.experts,
        demo_cells,
        resolution=cfg.map_resolution * cfg.mdp_factor,
    )


def write_tables(out: Path, res: PipelineResult, head: str) -> None:
    """The four tables (Markdown + CSV) and ``summary.md``."""
    texts = [
        write_table(res.weights_table, out / "weights", "Weights per model (reward channels)"),
        write_table(
            res.hausdorff_table, out / "hausdorff", "Modified Hausdorff distance to the expert (m)"
        ),
        write_table(res.segmentation_table, out / "segmentation", "Segmentation: USSL vs refined"),
        write_table(res.counts_table, out / "label_counts", "Label counts per class"),
    ]
    texts += write_evidence_table(res.evidence_table, out)
    summary = (
        [
            "# Pipeline: images -> USSL -> refinement -> RABRL / maxent -> costmaps -> plans",
            "",
            head,
            "",
        ]
        + [f"- {line}" for line in res.ranking]
        + [f"- note: {line}" for line in res.notes]
        + [""]
        + texts
    )
    (out / "summary.md").write_text("\n".join(summary) + "\n")
