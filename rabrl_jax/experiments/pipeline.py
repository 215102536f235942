"""The combined pipeline, from unlabeled images to risk-averse costmaps (SPEC 9.5, 10).

Stages:

1. **Images.** A drive over the renderer's default scene (grass south, gravel in the middle,
   road north, buildings; :mod:`perception.render`), or a ROS bag (:mod:`perception.io`).
2. **USSL** (:mod:`perception.ussl`) learns abstract labels from the unlabeled stream and
   labels every frame.
3. **Projection** of the label images onto a map grid (``map_resolution`` metres, up to
   ``MAX_RANGE`` metres from the camera) and per-cell label shares.
4. **Traversal evidence** from the per-terrain demonstrations (the drive's runs over one
   terrain, trimmed by 1 m at each end) and **refinement** (SPEC 9.2) at ``epsilon`` 0.8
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
and ``paths.png``. Run ``python experiments/pipeline.py --out DIR`` or ``rabrl pipeline
rendered``.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from perception.camera import MapGrid, ground_rays, label_shares, project_stream
from perception.classes import CLASS_NAMES, GRASS, GRAVEL, N_CLASSES, ROAD, TERRAIN_CLASSES
from perception.evidence import poses_to_cells, traversal_evidence
from perception.metrics import segmentation_metrics
from perception.refine import Refinement, refine_label_image, refine_labels, terrain_feature_map
from perception.render import (
    Building,
    Scene,
    default_camera,
    drive_poses,
    render_drive,
    terrain_demonstrations,
)
from perception.ussl import USSLConfig, USSLResult, fit_stream

__all__ = [
    "PipelineConfig",
    "default_config",
    "main",
    "pipeline_drive",
    "pipeline_scene",
    "load_bag_plan",
    "run",
    "run_bag",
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
        runs: Number of planning runs.
        maxent_steps: Gradient steps of the baseline.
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
    runs: int = 3
    maxent_steps: int = 150

    def __post_init__(self) -> None:
        if int(self.frames) < 2:
            raise ValueError(f"frames must be >= 2, got {self.frames}")
        if len(self.size) != 2 or min(self.size) < 16:
            raise ValueError(f"size must be (width, height) >= 16 pixels, got {self.size}")
        if int(self.mdp_factor) < 1:
            raise ValueError(f"mdp_factor must be >= 1, got {self.mdp_factor}")
        if not (0.0 <= self.epsilon <= 1.0):
            raise ValueError(f"epsilon must be in [0, 1], got {self.epsilon}")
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


# ----------------------------------------------------------------------------------------------
# Stages


def pipeline_scene(resolution: float = 0.25) -> Scene:
    """The pipeline's 48 m x 36 m scene: a road network over grass, and two gravel fields.

    A road band across the map (``y`` about 22-26 m) and a road south from it (``x`` 30-34
    m); a gravel field south-west of the junction (``x`` 3-26 m, ``y`` 8-16 m) and one in
    the north-east corner; grass elsewhere. Two buildings on the west edge and a building
    row beyond the east edge. Routes from the south to the north must pass the gravel field
    (east of it on grass, or on the road).
    """
    grid = MapGrid(int(round(36 / resolution)), int(round(48 / resolution)), resolution)
    c = grid.cell_centers()
    xx, yy = c[..., 0], c[..., 1]
    y_road = 22.0 + 0.6 * np.sin(xx / 5.0)
    road = ((yy >= y_road) & (yy < y_road + 4.0)) | ((xx >= 30.0) & (xx < 34.0) & (yy < y_road))
    gravel = ((xx >= 3.0) & (xx < 26.0 + 0.8 * np.sin(yy / 2.0)) & (yy >= 8.0) & (yy < 16.0)) | (
        (xx >= 37.0) & (yy >= 29.0)
    )
    terrain = np.where(road, ROAD, np.where(gravel, GRAVEL, GRASS)).astype(np.int64)
    buildings = (
        Building(0.5, 28.0, 2.5, 34.0, 4.0),
        Building(0.5, 0.5, 2.5, 5.0, 3.0),
        Building(60.0, -20.0, 70.0, 60.0, 12.0),
    )
    return Scene(terrain, grid, buildings)


def pipeline_drive(step: float = 0.25) -> np.ndarray:
    """A serpentine drive over :func:`pipeline_scene` that crosses every terrain."""
    wp = np.array(
        [
            [5.0, 4.0],
            [44.0, 4.0],
            [44.0, 12.0],
            [5.0, 12.0],
            [5.0, 24.0],
            [44.0, 24.0],
            [44.0, 32.0],
            [6.0, 32.0],
        ]
    )
    return drive_poses(wp, step)


def render_stream(cfg: PipelineConfig, scene: Scene | None = None) -> dict[str, Any]:
    """Render the drive and cut its per-terrain demonstrations (stage 1)."""
    scene = pipeline_scene() if scene is None else scene
    sg = scene.grid
    factor = cfg.map_resolution / sg.resolution
    grid = MapGrid(
        int(np.ceil(sg.rows / factor)),
        int(np.ceil(sg.cols / factor)),
        cfg.map_resolution,
        sg.origin_x,
        sg.origin_y,
    )
    camera = default_camera(*cfg.size)
    poses = pipeline_drive(0.25)
    idx = np.unique(np.linspace(0, len(poses) - 1, int(cfg.frames)).round().astype(int))
    rgb, gt = render_drive(scene, camera, poses[idx])
    demos = terrain_demonstrations(scene, poses, trim=4, min_length=4)
    return {
        "scene": scene,
        "grid": grid,
        "camera": camera,
        "frame_poses": poses[idx],
        "rgb": rgb,
        "gt": gt,
        "demo_cells": [poses_to_cells(d.poses, grid) for d in demos],
        "demo_terrains": [TERRAIN_CLASSES.index(d.terrain) for d in demos],
    }


def label_classes(joint: np.ndarray) -> np.ndarray:
    """Ground-truth class of each label: the class it overlaps most (-1 for empty labels)."""
    j = np.asarray(joint)
    return np.where(j.sum(axis=0) > 0, j.argmax(axis=0), -1)


def reward_basis(
    shares: np.ndarray, refinement: Refinement, factor: int, max_unmapped: int
) -> tuple[np.ndarray, list[int]]:
    """Refined feature maps on the MDP grid (stage 5).

    Args:
        shares: ``[M, rows, cols]`` label shares on the projection grid.
        refinement: The refinement at the pipeline's ``epsilon``.
        factor: Block size of the MDP cells in projection cells.
        max_unmapped: Most unmapped channels kept.

    Returns:
        ``(phi [H, W, D], unmapped)``: the terrain channels of the refinement, then the kept
        unmapped channels; ``unmapped`` lists the label of each kept unmapped channel (the
        last one also holds the labels beyond ``max_unmapped``, if any).
    """
    fm = terrain_feature_map(shares, refinement)  # [rows, cols, Kc + U]
    rows, cols, d = fm.shape
    hh, ww = -(-rows // factor), -(-cols // factor)
    pad = np.zeros((hh * factor, ww * factor, d))
    pad[:rows, :cols] = fm
    coarse = pad.reshape(hh, factor, ww, factor, d).mean(axis=(1, 3))
    kc = len(refinement.terrain_channels)
    mass = coarse[..., kc:].sum(axis=(0, 1))
    order = [int(i) for i in np.argsort(-mass, kind="stable") if mass[i] > 0]
    keep = order[: int(max_unmapped)]
    rest = order[int(max_unmapped) :]
    un = [coarse[..., kc + i] for i in keep]
    if rest and un:
        un[-1] = un[-1] + sum(coarse[..., kc + i] for i in rest)
    phi = np.concatenate([coarse[..., :kc]] + [u[..., None] for u in un], axis=-1)
    return phi, [int(refinement.unmapped_labels[i]) for i in keep]


def true_terrain(scene: Scene, grid_shape: tuple[int, int], factor: float) -> tuple:
    """Majority terrain class and passable mask of the scene on the MDP grid."""
    t = np.asarray(scene.terrain)
    fp = scene.footprint()
    f = int(round(factor))
    hh, ww = grid_shape
    lab = np.full((hh * f, ww * f), -1)
    lab[: t.shape[0], : t.shape[1]] = t
    blocked = np.ones((hh * f, ww * f), dtype=bool)
    blocked[: t.shape[0], : t.shape[1]] = fp
    lb = lab.reshape(hh, f, ww, f).transpose(0, 2, 1, 3).reshape(hh, ww, f * f)
    counts = np.stack([(lb == c).sum(-1) for c in range(N_CLASSES)], axis=-1)
    major = counts.argmax(-1)
    passable = ~blocked.reshape(hh, f, ww, f).any(axis=(1, 3))
    return major, passable


def hidden_cost(terrain: np.ndarray, passable: np.ndarray) -> np.ndarray:
    """The demonstrator's hidden cost map (road 1, grass 4, gravel 40; obstacles inf)."""
    cost = np.full(terrain.shape, 10.0)
    for c, v in HIDDEN_COST.items():
        cost[terrain == c] = v
    return np.where(passable, cost, np.inf)


def _cell(x: float, y: float, res: float) -> tuple[int, int]:
    return int(np.floor(y / res)), int(np.floor(x / res))


def reward_demonstrations(cost: np.ndarray, res: float) -> list[np.ndarray]:
    """Three least-cost demonstrations on the hidden cost (stage 6), in cells.

    Road to road across the junction (the road, not the diagonal over grass and gravel);
    grass to grass in the north-west (no road nearby: grass is the only way); and from
    south of the gravel field to north of it (around the field on grass).
    """
    from rabrl_jax.nav.planning import plan

    pairs = [
        ((6.0, 24.0), (32.0, 2.0)),
        ((5.0, 30.0), (30.0, 33.0)),
        ((10.0, 5.0), (12.0, 19.0)),
    ]
    return [plan(cost, _cell(*a, res), _cell(*b, res)) for a, b in pairs]


def planning_runs(
    terrain: np.ndarray, passable: np.ndarray, n: int, seed: int
) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """``n`` (start, goal) cell pairs drawn from the seed: a start on the grass south of the
    gravel field, a goal on the grass in the north-west."""
    rng = np.random.default_rng([seed, 10])
    h, w = terrain.shape
    rows, cols = np.indices((h, w))
    inner = (rows > 1) & (rows < h - 2) & (cols > 1) & (cols < w - 2) & passable
    south = np.flatnonzero(
        (terrain == GRASS) & inner & (rows < 0.18 * h) & (cols > 0.15 * w) & (cols < 0.55 * w)
    )
    north = np.flatnonzero((terrain == GRASS) & inner & (rows > 0.78 * h) & (cols < 0.7 * w))
    if south.size == 0 or north.size == 0:
        raise ValueError("the scene has no grass start or goal cells for the planning runs")
    out = []
    for _ in range(int(n)):
        a, b = rng.choice(south), rng.choice(north)
        out.append(((int(a // w), int(a % w)), (int(b // w), int(b % w))))
    return out


def fit_models(mdp, demos, cfg: PipelineConfig) -> dict[str, Any]:
    """RABRL (modified uniform prior, risk-averse weights) and the maxent baseline."""
    import rabrl_jax as rj
    from rabrl_jax.engine.baseline import maxent_irl

    space = rj.RewardSpace(cfg.values, mdp.num_features)
    c = rj.default_step_cost(mdp, space, cfg.beta)
    t0 = time.perf_counter()
    post = rj.discrete_posterior(
        mdp, demos, space, beta=cfg.beta, prior=rj.priors.modified_uniform(), step_cost=c
    )
    t1 = time.perf_counter()
    w_b = maxent_irl(
        mdp,
        demos,
        beta=cfg.beta,
        step_cost=c,
        bounds=(min(cfg.values), max(cfg.values)),
        num_steps=cfg.maxent_steps,
    )
    t2 = time.perf_counter()
    return {
        "step_cost": c,
        "rabrl": np.asarray(rj.risk_averse_weights(post, cfg.epsilon), np.float64),
        "maxent": np.asarray(w_b, np.float64),
        "entropy": np.asarray(post.entropy()),
        "mean": np.asarray(post.mean()),
        "posterior_seconds": t1 - t0,
        "maxent_seconds": t2 - t1,
        "space_size": space.size,
    }


# ----------------------------------------------------------------------------------------------
# Tables and figures


def _write_table(rows: list[dict[str, Any]], stem: Path, title: str) -> str:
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


_CLASS_COLOURS = np.array(
    [[60, 160, 50], [170, 160, 140], [70, 70, 80], [130, 180, 250], [170, 70, 50], [0, 0, 0]],
    dtype=np.uint8,
)


def _palette(n: int, seed: int = 7) -> np.ndarray:
    return np.random.default_rng(seed).integers(30, 256, size=(max(n, 1), 3)).astype(np.uint8)


def _refined_rgb(ch: np.ndarray, refinement: Refinement, n_labels: int) -> np.ndarray:
    n_t = len(refinement.terrain_channels)
    pal = np.zeros((max(refinement.n_channels, 1), 3), dtype=np.uint8)
    terrain_rgb = _CLASS_COLOURS[np.asarray(TERRAIN_CLASSES)]
    if refinement.n_terrains > len(terrain_rgb):  # a bag with other terrains
        terrain_rgb = _palette(refinement.n_terrains, seed=3)
    pal[:n_t] = terrain_rgb[refinement.terrain_channels]
    pal[n_t : refinement.n_channels] = _palette(n_labels)[refinement.unmapped_labels]
    img = np.full((*ch.shape, 3), (255, 0, 255), dtype=np.uint8)
    img[ch >= 0] = pal[ch[ch >= 0]]
    return img


def _figure_segmentation(path: Path, stream, labels, refinement, n_labels) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(labels)
    picks = sorted({n // 6, n // 2, (5 * n) // 6})
    fig, axes = plt.subplots(len(picks), 4, figsize=(12, 2.4 * len(picks)), squeeze=False)
    for r, k in enumerate(picks):
        panels = [(stream["rgb"][k], "frame")]
        if stream.get("gt") is not None:
            panels.append((_CLASS_COLOURS[stream["gt"][k]], "ground truth"))
        else:
            panels.append((np.zeros_like(stream["rgb"][k]), "(no ground truth)"))
        panels.append((_palette(n_labels)[labels[k]], f"USSL ({n_labels} labels)"))
        ch = refine_label_image(labels[k], refinement)
        panels.append((_refined_rgb(ch, refinement, n_labels), "refined (magenta: discarded)"))
        for ax, (img, title) in zip(axes[r], panels, strict=True):
            ax.imshow(img)
            ax.set_title(title, fontsize=9)
            ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def _figure_paths(path: Path, terrain, passable, phi, names, runs, paths, experts, demos) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    true_rgb = _CLASS_COLOURS[np.clip(terrain, 0, N_CLASSES - 1)].copy()
    true_rgb[~passable] = (0, 0, 0)
    kc = sum(n in TERRAIN_NAMES for n in names)
    perc = np.zeros((*phi.shape[:2], 3), dtype=np.uint8)
    if kc:
        best = phi[..., :kc].argmax(-1)
        cls = np.array([TERRAIN_CLASSES[TERRAIN_NAMES.index(n)] for n in names[:kc]])
        perc = _CLASS_COLOURS[cls[best]].copy()
        perc[phi[..., :kc].sum(-1) <= 0] = (255, 255, 255)
    perc[~passable] = (0, 0, 0)
    fig, axes = plt.subplots(1, 2, figsize=(13, 5))
    styles = {"expert": ("w", "-"), "rabrl": ("m", "--"), "maxent": ("y", ":")}
    for ax, img, title in ((axes[0], true_rgb, "true terrain"), (axes[1], perc, "perceived")):
        ax.imshow(img, origin="lower")
        ax.set_title(title)
        for d in demos:
            ax.plot(d[:, 1], d[:, 0], color="c", lw=1, alpha=0.7)
        for k in range(len(runs)):
            for name, cells in (("expert", experts[k]),) + tuple((m, paths[m][k]) for m in MODELS):
                col, ls = styles[name]
                ax.plot(
                    cells[:, 1],
                    cells[:, 0],
                    color=col,
                    ls=ls,
                    lw=1.5,
                    label=name if k == 0 else None,
                )
    axes[0].legend(loc="upper left", fontsize=8)
    fig.suptitle("demonstrations (cyan), expert and planned paths")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


# ----------------------------------------------------------------------------------------------
# Driver


def _fmt(v: float, nd: int = 3) -> str:
    return "undefined" if v is None or not np.isfinite(v) else f"{v:.{nd}f}"


def run(
    out_dir: str | Path,
    config: PipelineConfig | None = None,
    *,
    small: bool = False,
    seed: int = 0,
    figures: bool = True,
    verbose: bool = False,
) -> dict[str, Any]:
    """Run the whole pipeline on the rendered drive and write its tables and figures.

    Args:
        out_dir: Output folder (created).
        config: Settings (default: :func:`default_config` of ``small``).
        small: The reduced settings (ignored when ``config`` is given).
        seed: Seed of the planning runs' start and goal cells.
        figures: Write the PNG figures.
        verbose: Print progress.

    Returns:
        A dict with ``weights`` (per model ``[D]``), ``channels`` (the names of the ``D``
        reward channels), ``entropy``, ``hausdorff`` (per model ``[runs]``), the tables
        (lists of row dicts) ``weights_table``, ``hausdorff_table``, ``segmentation_table``,
        ``counts_table``, ``n_labels`` (USSL), ``frames_per_second`` and ``seconds``.
    """
    import jax.numpy as jnp

    import rabrl_jax as rj
    from rabrl_jax.nav.costmap import costmap
    from rabrl_jax.nav.metrics import modified_hausdorff
    from rabrl_jax.nav.planning import plan

    cfg = default_config(small) if config is None else config
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()

    def say(msg: str) -> None:
        if verbose:
            print(f"[{time.perf_counter() - t_start:6.1f} s] {msg}", flush=True)

    stream = render_stream(cfg)
    say(f"rendered {len(stream['rgb'])} frames at {cfg.size[0]}x{cfg.size[1]}")
    seg: USSLResult = fit_stream(stream["rgb"], cfg.ussl)
    labels = seg.labels
    n_labels = seg.n_labels
    say(
        f"USSL: {n_labels} labels from {len(seg.local.sizes)} local models, "
        f"{seg.frames_per_second:.1f} frames/s"
    )

    rays = ground_rays(stream["camera"], max_range=MAX_RANGE)
    counts = project_stream(labels, stream["frame_poses"], rays, stream["grid"], n_labels)
    shares = label_shares(counts)
    evidence = traversal_evidence(
        shares, stream["demo_cells"], stream["demo_terrains"], len(TERRAIN_CLASSES)
    )
    gt = stream["gt"]
    before = segmentation_metrics(gt, labels, N_CLASSES, n_labels)
    lab_cls = label_classes(before.joint)
    refinements = {
        eps: refine_labels(evidence, eps, label_classes=lab_cls, class_names=CLASS_NAMES)
        for eps in sorted(set(SEG_EPSILONS) | {cfg.epsilon}, reverse=True)
    }
    ref = refinements[cfg.epsilon]

    # segmentation metrics: original vs refined
    def seg_row(name, m, n_lab, coverage):
        row = {"model": name, "labels": n_lab}
        for c in TERRAIN_CLASSES + (3, 4):
            row[f"acc_{CLASS_NAMES[c]}"] = _fmt(float(m.accuracy[c]))
        row |= {
            "mean_acc": _fmt(m.mean_accuracy),
            "H(S|T)": _fmt(m.over_entropy),
            "H(T|S)": _fmt(m.under_entropy),
            "pixels_kept": _fmt(coverage),
        }
        return row

    seg_rows = [seg_row("USSL (original)", before, n_labels, 1.0)]
    for eps in SEG_EPSILONS:
        r = refinements[eps]
        ch = np.stack([refine_label_image(lab, r) for lab in labels])
        m = segmentation_metrics(gt, ch, N_CLASSES, max(r.n_channels, 1))
        seg_rows.append(seg_row(f"refined eps={eps:g}", m, r.n_channels, float((ch >= 0).mean())))
    count_rows = []
    for eps in SEG_EPSILONS:
        for row in refinements[eps].counts.rows():
            count_rows.append({"epsilon": eps} | row)
    say(
        "refinement: "
        + ", ".join(f"eps {e:g}: {refinements[e].n_channels} channels" for e in SEG_EPSILONS)
    )

    # reward basis and MDP
    phi, unmapped = reward_basis(shares, ref, cfg.mdp_factor, cfg.max_unmapped)
    channels = [TERRAIN_NAMES[j] for j in ref.terrain_channels] + [
        f"unmapped L{m}" for m in unmapped
    ]
    res = cfg.map_resolution * cfg.mdp_factor
    terrain, passable = true_terrain(
        stream["scene"], phi.shape[:2], res / stream["scene"].grid.resolution
    )
    dtype = jnp.float64 if _x64() else jnp.float32
    mdp = rj.GridMDP(phi, passable, 8, dtype=dtype, resolution=res)
    hcost = hidden_cost(terrain, passable)
    demo_cells = reward_demonstrations(hcost, res)
    demos = [rj.Demonstration(c) for c in demo_cells]
    say(
        f"MDP {mdp.shape[0]}x{mdp.shape[1]}, D = {mdp.num_features} ({', '.join(channels)}), "
        f"{len(demos)} demonstrations of {[len(d) for d in demos]} cells"
    )
    fit = fit_models(mdp, demos, cfg)
    say(
        f"posterior over {fit['space_size']} weight vectors in {fit['posterior_seconds']:.1f} s, "
        f"maxent in {fit['maxent_seconds']:.1f} s"
    )

    # planning runs
    runs = planning_runs(terrain, passable, cfg.runs, seed)
    experts = [plan(hcost, s, g) for s, g in runs]
    paths = {m: [] for m in MODELS}
    mhd = {m: [] for m in MODELS}
    for m in MODELS:
        cost = costmap(mdp, fit[m], c_min=1.0, reference=max(cfg.values))
        for (s, g), ex in zip(runs, experts, strict=True):
            p = plan(cost, s, g)
            paths[m].append(p)
            mhd[m].append(modified_hausdorff(ex, p, res))

    weight_rows = []
    for m in MODELS:
        row = {"model": m}
        row |= {ch: _fmt(float(w)) for ch, w in zip(channels, fit[m], strict=True)}
        weight_rows.append(row)
    weight_rows.append(
        {"model": "rabrl entropy"}
        | {ch: _fmt(float(h)) for ch, h in zip(channels, fit["entropy"], strict=True)}
    )
    weight_rows.append(
        {"model": "rabrl posterior mean"}
        | {ch: _fmt(float(h)) for ch, h in zip(channels, fit["mean"], strict=True)}
    )
    h_rows = []
    for m in MODELS:
        v = np.asarray(mhd[m])
        h_rows.append(
            {
                "model": m,
                "mean_m": _fmt(float(v.mean())),
                "median_m": _fmt(float(np.median(v))),
                "best_m": _fmt(float(v.min())),
                "worst_m": _fmt(float(v.max())),
                "runs": ", ".join(f"{x:.2f}" for x in v),
            }
        )

    texts = [
        _write_table(weight_rows, out / "weights", "Weights per model (reward channels)"),
        _write_table(h_rows, out / "hausdorff", "Modified Hausdorff distance to the expert (m)"),
        _write_table(seg_rows, out / "segmentation", "Segmentation: USSL vs refined"),
        _write_table(count_rows, out / "label_counts", "Label counts per class"),
    ]
    if figures:
        _figure_segmentation(out / "segmentation.png", stream, labels, ref, n_labels)
        _figure_paths(
            out / "paths.png", terrain, passable, phi, channels, runs, paths, experts, demo_cells
        )
    seconds = time.perf_counter() - t_start
    rank = _ranking(channels, fit)
    summary = (
        [
            "# Pipeline: images -> USSL -> refinement -> RABRL / maxent -> costmaps -> plans",
            "",
            f"{len(labels)} frames at {cfg.size[0]}x{cfg.size[1]}, USSL {n_labels} labels "
            f"({seg.frames_per_second:.1f} frames/s), map {mdp.shape[0]}x{mdp.shape[1]} cells of "
            f"{res:g} m, D = {mdp.num_features}, beta {cfg.beta:g}, epsilon {cfg.epsilon:g}, "
            f"W = {list(cfg.values)}, step cost {fit['step_cost']:.3f}, seed {seed}, "
            f"{seconds:.1f} s",
            "",
        ]
        + [f"- {line}" for line in rank]
        + [""]
        + texts
    )
    (out / "summary.md").write_text("\n".join(summary) + "\n")
    say(f"done in {seconds:.1f} s")
    return {
        "weights": {m: fit[m] for m in MODELS},
        "channels": channels,
        "entropy": fit["entropy"],
        "hausdorff": {m: np.asarray(mhd[m]) for m in MODELS},
        "weights_table": weight_rows,
        "hausdorff_table": h_rows,
        "segmentation_table": seg_rows,
        "counts_table": count_rows,
        "ranking": rank,
        "n_labels": n_labels,
        "refined_channels": {e: refinements[e].n_channels for e in SEG_EPSILONS},
        "frames_per_second": seg.frames_per_second,
        "seconds": seconds,
        "paths": paths,
        "experts": experts,
    }


def _x64() -> bool:
    import jax

    return bool(jax.config.jax_enable_x64)


def _ranking(channels: list[str], fit: dict[str, Any]) -> list[str]:
    """One line per model: the terrain order, whether road > grass > gravel holds (when those
    are the terrains) and whether the unmapped labels get the lowest weight."""
    lines = []
    for m in MODELS:
        w = dict(zip(channels, fit[m], strict=True))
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
            low = float(np.min(fit[m]))
            line += (
                "; unmapped labels at the lowest weight: "
                f"{'yes' if all(w[c] <= low for c in un) else 'no'}"
            )
        lines.append(line)
    return lines


# ----------------------------------------------------------------------------------------------
# ROS bags


def _intervals(value: Any, what: str) -> list[tuple[float, float]]:
    try:
        out = [(float(a), float(b)) for a, b in value]
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a list of [start_s, end_s] intervals") from None
    if not out or any(not (b > a) for a, b in out):
        raise ValueError(f"{what}: every interval needs start < end, got {value!r}")
    return out


def load_bag_plan(path: str | Path) -> dict[str, Any]:
    """Read the YAML that tells :func:`run_bag` what the bag's drive did.

    Format (times in seconds from the first image of the bag)::

        terrains:               # per-terrain demonstrations (at least one interval each)
          road: [[0.0, 4.5]]
          grass: [[5.0, 9.0], [20.0, 22.0]]
          gravel: [[10.0, 14.0]]
        reward_demos:           # optional: demonstrations for reward learning
          - [0.0, 14.0]
        map:                    # optional; default: the poses' bounding box + max_range
          resolution: 0.5
          origin: [-20.0, -20.0]
          size: [80, 80]        # rows, cols
        max_range: 12.0         # optional projection range (metres)

    Raises:
        FileNotFoundError: When the file does not exist.
        ValueError: Naming the malformed field.
    """
    from perception.io import read_yaml_mapping

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"terrains YAML not found: {p}")
    meta = read_yaml_mapping(p, "a mapping with a 'terrains' entry")
    if not isinstance(meta.get("terrains"), dict):
        raise ValueError(f"{p}: needs a 'terrains' mapping of terrain name -> intervals")
    if not meta["terrains"]:
        raise ValueError(f"{p}: 'terrains' is empty")
    terrains = {str(k): _intervals(v, f"{p}: terrains.{k}") for k, v in meta["terrains"].items()}
    demos = [_intervals([d], f"{p}: reward_demos")[0] for d in meta.get("reward_demos", []) or []]
    grid = None
    if meta.get("map") is not None:
        m = meta["map"]
        try:
            rows, cols = (int(v) for v in m["size"])
            x0, y0 = (float(v) for v in m["origin"])
            grid = MapGrid(rows, cols, float(m["resolution"]), x0, y0)
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(
                f"{p}: map needs resolution, origin [x, y], size [rows, cols] ({e})"
            ) from None
    max_range = float(meta.get("max_range", MAX_RANGE))
    if not max_range > 0:
        raise ValueError(f"{p}: max_range must be positive")
    return {"terrains": terrains, "reward_demos": demos, "grid": grid, "max_range": max_range}


def _bag_grid(poses: np.ndarray, resolution: float, margin: float) -> MapGrid:
    lo = np.floor((poses[:, :2].min(axis=0) - margin) / resolution) * resolution
    hi = poses[:, :2].max(axis=0) + margin
    cols, rows = (int(v) for v in np.ceil((hi - lo) / resolution))
    return MapGrid(rows, cols, resolution, float(lo[0]), float(lo[1]))


def _poses_in(times: np.ndarray, poses: np.ndarray, intervals) -> list[np.ndarray]:
    return [poses[(times >= a) & (times <= b)] for a, b in intervals]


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
) -> dict[str, Any]:
    """The pipeline on a ROS bag: images and poses -> USSL -> refinement -> weights, costmaps.

    The bag's images are paired with its poses (:func:`perception.io.read_bag`); the camera
    (intrinsics and mounting) comes from ``camera_yaml``
    (:func:`perception.io.load_camera_yaml`), and ``terrains_yaml`` says when the drive was
    on which terrain (:func:`load_bag_plan`). The map has no obstacle layer (every cell is
    passable) and there is no ground truth, so there are no segmentation metrics and no
    expert: the outputs are the label counts per ``epsilon``, the reward channels on the map
    (``features.npz``), and with ``reward_demos`` the weights of both models and their
    costmaps (``costmap_<model>.{pgm,yaml}``, nav2 convention).

    Returns:
        A dict like :func:`run`'s, without the Hausdorff and segmentation-metric tables.
    """
    import jax.numpy as jnp

    import rabrl_jax as rj
    from perception.io import load_camera_yaml, read_bag
    from rabrl_jax.nav.costmap import costmap, save_costmap

    cfg = default_config(False) if config is None else config
    out = Path(out_dir)
    t_start = time.perf_counter()

    def say(msg: str) -> None:
        if verbose:
            print(f"[{time.perf_counter() - t_start:6.1f} s] {msg}", flush=True)

    plan_ = load_bag_plan(terrains_yaml)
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
    grid = plan_["grid"] or _bag_grid(stream.poses, cfg.map_resolution, plan_["max_range"])
    rays = ground_rays(camera, max_range=plan_["max_range"])
    counts = project_stream(labels, stream.poses, rays, grid, n_labels)
    shares = label_shares(counts)
    names = list(plan_["terrains"])
    demo_cells, demo_terrains = [], []
    for j, name in enumerate(names):
        for poses in _poses_in(times, stream.poses, plan_["terrains"][name]):
            if len(poses) == 0:
                raise ValueError(f"terrain {name!r}: an interval holds no frame of the bag")
            demo_cells.append(poses_to_cells(poses, grid))
            demo_terrains.append(j)
    evidence = traversal_evidence(shares, demo_cells, demo_terrains, len(names))
    refinements = {
        eps: refine_labels(evidence, eps) for eps in sorted(set(SEG_EPSILONS) | {cfg.epsilon})
    }
    ref = refinements[cfg.epsilon]
    count_rows = []
    for eps in SEG_EPSILONS:
        r = refinements[eps]
        count_rows.append(
            {
                "epsilon": eps,
                "initial": r.n_labels,
                "discarded": int(r.discarded.sum()),
                "mapped": int(r.mapped.sum()),
                "unmapped": int(r.unmapped.sum()),
                "final": r.n_channels,
            }
        )
    phi, unmapped = reward_basis(shares, ref, cfg.mdp_factor, cfg.max_unmapped)
    channels = [names[j] for j in ref.terrain_channels] + [f"unmapped L{m}" for m in unmapped]
    res = grid.resolution * cfg.mdp_factor
    np.savez_compressed(
        out / "features.npz",
        phi=phi,
        channels=np.asarray(channels),
        resolution=res,
        origin=np.array([grid.origin_x, grid.origin_y]),
    )
    texts = [_write_table(count_rows, out / "label_counts", "Label counts per epsilon")]
    result: dict[str, Any] = {
        "channels": channels,
        "n_labels": n_labels,
        "refined_channels": {e: refinements[e].n_channels for e in SEG_EPSILONS},
        "counts_table": count_rows,
        "frames_per_second": seg.frames_per_second,
        "phi": phi,
    }
    if figures:
        _figure_segmentation(
            out / "segmentation.png", {"rgb": stream.images, "gt": None}, labels, ref, n_labels
        )
    if plan_["reward_demos"]:
        dtype = jnp.float64 if _x64() else jnp.float32
        mdp = rj.GridMDP(
            phi, None, 8, dtype=dtype, resolution=res, origin=(grid.origin_x, grid.origin_y)
        )
        demos = []
        for k, poses in enumerate(_poses_in(times, stream.poses, plan_["reward_demos"])):
            if len(poses) < 2:
                raise ValueError(f"reward demonstration {k}: fewer than 2 frames in its interval")
            demos.append(
                rj.Demonstration.from_poses(
                    poses, resolution=res, origin=(grid.origin_x, grid.origin_y), shape=mdp.shape
                )
            )
        fit = fit_models(mdp, demos, cfg)
        weight_rows = [
            {"model": m} | {ch: _fmt(float(v)) for ch, v in zip(channels, fit[m], strict=True)}
            for m in MODELS
        ]
        weight_rows.append(
            {"model": "rabrl entropy"}
            | {ch: _fmt(float(v)) for ch, v in zip(channels, fit["entropy"], strict=True)}
        )
        texts.insert(0, _write_table(weight_rows, out / "weights", "Weights per model"))
        for m in MODELS:
            cost = costmap(mdp, fit[m], c_min=1.0, reference=max(cfg.values))
            save_costmap(
                out / f"costmap_{m}", cost, resolution=res, origin=(grid.origin_x, grid.origin_y)
            )
        result |= {
            "weights": {m: fit[m] for m in MODELS},
            "entropy": fit["entropy"],
            "weights_table": weight_rows,
            "ranking": _ranking(channels, fit),
        }
    seconds = time.perf_counter() - t_start
    (out / "summary.md").write_text(
        "\n".join(
            [
                f"# Pipeline on {Path(bag).name}",
                "",
                f"{len(stream)} frames, USSL {n_labels} labels, map {phi.shape[0]}x{phi.shape[1]} "
                f"cells of {res:g} m, D = {phi.shape[-1]} ({', '.join(channels)}), {seconds:.1f} s",
                "",
            ]
            + [f"- {line}" for line in result.get("ranking", [])]
            + [""]
            + texts
        )
        + "\n"
    )
    result["seconds"] = seconds
    say(f"done in {seconds:.1f} s")
    return result


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="results/pipeline", help="output folder")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--small", action="store_true", help="reduced settings (tests)")
    p.add_argument("--frames", type=int, default=None, help="rendered frames")
    p.add_argument("--beta", type=float, default=None, help=f"demonstrator confidence ({BETA})")
    p.add_argument("--no-figures", action="store_true")
    args = p.parse_args(argv)
    cfg = default_config(args.small)
    if args.frames is not None:
        cfg = replace(cfg, frames=args.frames)
    if args.beta is not None:
        cfg = replace(cfg, beta=args.beta)
    res = run(args.out, cfg, seed=args.seed, figures=not args.no_figures, verbose=True)
    print_summary(res)
    print(f"wrote {args.out}")
    return 0


def print_summary(res: dict[str, Any]) -> None:
    """Print the weight and Hausdorff tables, segmentation metrics and the ranking."""
    for title, rows in (
        ("weights", res.get("weights_table")),
        ("modified Hausdorff (m)", res.get("hausdorff_table")),
        ("segmentation", res.get("segmentation_table")),
    ):
        if not rows:
            continue
        print(f"{title}:")
        for r in rows:
            print("  " + ", ".join(f"{k}={v}" for k, v in r.items()))
    for line in res.get("ranking", []):
        print(line)


if __name__ == "__main__":
    sys.exit(main())
