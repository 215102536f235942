"""The source's three over-segmentation simulator experiments, end to end (§9.2, 9.3).

Render a drive over grass, gravel and road (the per-terrain pieces of the drive are the
demonstrations), simulate an over-segmentation of every frame with each experiment's
settings, project the labels onto the map, count traversal evidence, refine with
``epsilon = 0.8`` and write, per experiment, into the output folder:

* ``expN_evidence.{md,csv}``: traversal evidence (4.1) per label and terrain;
* ``expN_entropy.{md,csv}``: per-label entropy (4.3), decision and assignment;
* ``expN_counts.{md,csv}``: label counts per ground-truth class (initial, discarded,
  mapped, unmapped, final);
* ``expN_frame.png``: ground truth | over-segmented | refined for one frame;

plus ``summary.md``. Run as ``rabrl perception-sim --out DIR``.

Choices this script makes (§9.2 leaves them open):

* Labels are projected onto a 0.5 m map grid up to 12 m from the camera, and the evidence
  (4.1) counts each trajectory state by the share of its cell's hits that hold the label
  (:func:`perception.evidence.label_shares`). With binary occupancy (a cell holds every label
  that hit it even once) the accumulated frames saturate the cells: in experiment 3 the
  misclassified superpixels then put the common terrain labels on every terrain's cells
  and refinement discards them along with the noise.
* The demonstrations are the drive's runs over one terrain, trimmed by 4 poses (1 m) at
  each end to stay clear of the borders.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from perception.camera import MapGrid, ground_rays, project_stream
from perception.classes import CLASS_NAMES, TERRAIN_CLASSES
from perception.evidence import label_shares, poses_to_cells, traversal_evidence
from perception.metrics import segmentation_metrics
from perception.refine import (
    Refinement,
    refine_label_image,
    refine_labels,
    refined_channel_names,
)
from perception.render import render_drive, terrain_demonstrations
from perception.scenes import default_camera, default_drive, default_scene
from perception.simulate import experiment_config, label_space, simulate_stream
from rabrl_jax.experiments.pipeline.report import write_table

EPSILON = 0.8
MAX_RANGE = 12.0  # metres; far ground is too coarse in the image to project reliably
TERRAIN_NAMES = tuple(CLASS_NAMES[c] for c in TERRAIN_CLASSES)


def refined_classes(label_image: np.ndarray, refinement: Refinement) -> np.ndarray:
    """Refined label image as terrain class ids; -1 elsewhere (discarded or unmapped)."""
    ch = refine_label_image(label_image, refinement)
    terr = np.asarray(TERRAIN_CLASSES)[refinement.terrain_channels]
    out = np.full(ch.shape, -1, dtype=np.int64)
    is_t = (ch >= 0) & (ch < len(terr))
    out[is_t] = terr[ch[is_t]]
    return out


def prepare_drive(
    frames: int, size: tuple[int, int], step: float = 0.25, map_resolution: float = 0.5
) -> dict[str, Any]:
    """Render the default drive: ``frames`` frames evenly spaced along it, and the demos.

    The labels are projected onto a map grid of ``map_resolution`` metres covering the
    scene (coarser than the scene's 0.25 m terrain grid, so each traversed cell collects
    hits from more superpixels); the demonstrations are cells of that grid.
    """
    scene = default_scene()
    sg = scene.grid
    factor = map_resolution / sg.resolution
    grid = MapGrid(
        int(np.ceil(sg.rows / factor)),
        int(np.ceil(sg.cols / factor)),
        map_resolution,
        sg.origin_x,
        sg.origin_y,
    )
    camera = default_camera(*size)
    poses = default_drive(step)
    idx = np.unique(np.linspace(0, len(poses) - 1, int(frames)).round().astype(int))
    rgb, gt = render_drive(scene, camera, poses[idx])
    demos = terrain_demonstrations(scene, poses, trim=4, min_length=4)
    return {
        "scene": scene,
        "grid": grid,
        "camera": camera,
        "poses": poses,
        "frame_poses": poses[idx],
        "rgb": rgb,
        "gt": gt,
        "demo_cells": [poses_to_cells(d.poses, grid) for d in demos],
        "demo_terrains": [TERRAIN_CLASSES.index(d.terrain) for d in demos],
    }


def run_experiment(
    experiment: int, drive: dict[str, Any], seed: int, n_segments: int
) -> dict[str, Any]:
    """One simulator experiment on a prepared drive; returns its tables and arrays."""
    config = experiment_config(experiment, n_segments=n_segments)
    space = label_space(config)
    sim = simulate_stream(drive["gt"], config, seed=seed)
    labels = np.stack([f.labels for f in sim])
    rays = ground_rays(drive["camera"], max_range=MAX_RANGE)
    counts = project_stream(labels, drive["frame_poses"], rays, drive["grid"], space.n_labels)
    shares = label_shares(counts)
    evidence = traversal_evidence(
        shares, drive["demo_cells"], drive["demo_terrains"], len(TERRAIN_CLASSES)
    )
    ref = refine_labels(evidence, EPSILON, label_classes=space.label_class, class_names=CLASS_NAMES)
    refined = np.stack([refined_classes(lab, ref) for lab in labels])
    gt = drive["gt"]
    majority = np.stack([f.majority for f in sim])
    terrain_px = np.isin(gt, TERRAIN_CLASSES)
    before = segmentation_metrics(gt, labels, len(CLASS_NAMES), space.n_labels)

    evidence_rows = []
    entropy_rows = []
    for m, name in enumerate(space.names):
        row = {"label": name}
        row |= {t: round(float(evidence[m, j]), 3) for j, t in enumerate(TERRAIN_NAMES)}
        evidence_rows.append(row)
        if not ref.has_evidence[m]:
            decision, target = "unmapped", ""
        elif ref.discarded[m]:
            decision, target = "discarded", ""
        else:
            decision, target = "mapped", TERRAIN_NAMES[ref.assignment[m]]
        h = ref.entropy[m]
        entropy_rows.append(
            {
                "label": name,
                "entropy": "undefined" if np.isnan(h) else round(float(h), 4),
                "decision": decision,
                "terrain": target,
            }
        )
    assert ref.counts is not None
    return {
        "experiment": experiment,
        "config": config,
        "space": space,
        "refinement": ref,
        "labels": labels,
        "refined": refined,
        "majority": majority,
        "evidence": evidence_rows,
        "entropy": entropy_rows,
        "counts": ref.counts.rows(),
        "terrain_pixel_accuracy_vs_gt": float((refined[terrain_px] == gt[terrain_px]).mean()),
        "terrain_pixel_accuracy_vs_majority": float(
            (refined[terrain_px] == majority[terrain_px]).mean()
        ),
        "over_entropy": before.over_entropy,
        "under_entropy": before.under_entropy,
        "accuracy": {CLASS_NAMES[c]: float(a) for c, a in enumerate(before.accuracy)},
    }


_GT_COLOURS = np.array(
    [[60, 160, 50], [170, 160, 140], [70, 70, 80], [130, 180, 250], [170, 70, 50], [0, 0, 0]],
    dtype=np.uint8,
)


_NOISE_COLOURS = np.array(
    [[255, 140, 0], [230, 0, 200], [0, 200, 200], [200, 200, 0], [120, 0, 200], [255, 90, 90]],
    dtype=np.uint8,
)
_DISCARDED = np.array([255, 255, 255], dtype=np.uint8)  # white: no label colour is white


def _label_colours(space) -> np.ndarray:
    """``[M, 3]`` a colour per abstract label: its class's ground-truth colour in shades (dark
    to light over the class's labels), noisy labels in saturated hues that no class uses."""
    out = np.zeros((space.n_labels, 3), dtype=np.uint8)
    for m in range(space.n_labels):
        c, k = int(space.label_class[m]), int(space.label_index[m])
        if c < 0:
            out[m] = _NOISE_COLOURS[k % len(_NOISE_COLOURS)]
            continue
        n = int(np.sum(space.label_class == c))
        t = -0.2 + 0.7 * k / max(n - 1, 1) if n > 1 else 0.0  # darker .. lighter shades
        base = _GT_COLOURS[c].astype(float)
        shade = base + t * (255.0 - base) if t > 0 else base * (1.0 + t)
        out[m] = np.clip(np.rint(shade), 0, 235).astype(np.uint8)
    return out


def _legend(ax, colours, names, title: str, ncol: int = 2) -> None:
    from matplotlib.patches import Patch

    handles = [
        Patch(facecolor=np.asarray(c) / 255.0, edgecolor="0.4", label=n)
        for c, n in zip(colours, names, strict=True)
    ]
    ax.legend(
        handles=handles,
        title=title,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.02),
        ncol=ncol,
        fontsize=7,
        title_fontsize=8,
        frameon=False,
    )


def _write_figure(result: dict[str, Any], drive: dict[str, Any], frame: int, path: Path) -> None:
    """Rendered frame | ground truth | simulated labels | refined labels, each with a legend;
    refined: merged terrains in their ground-truth colours, unmapped labels in their label
    colours, discarded pixels white."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gt = drive["gt"][frame]
    lab = result["labels"][frame]
    refinement = result["refinement"]
    space = result["space"]
    colours = _label_colours(space)
    ch = refine_label_image(lab, refinement)
    n_t = len(refinement.terrain_channels)
    palette = np.zeros((refinement.n_channels, 3), dtype=np.uint8)
    palette[:n_t] = _GT_COLOURS[np.asarray(TERRAIN_CLASSES)[refinement.terrain_channels]]
    palette[n_t:] = colours[refinement.unmapped_labels]
    ref_img = np.empty((*ch.shape, 3), dtype=np.uint8)
    ref_img[:] = _DISCARDED
    ref_img[ch >= 0] = palette[ch[ch >= 0]]
    names = refined_channel_names(refinement, TERRAIN_NAMES, space.names)
    names = [f"{n} (merged)" if k < n_t else n for k, n in enumerate(names)]
    fig, axes = plt.subplots(1, 4, figsize=(18, 5.6))
    panels = [
        (drive["rgb"][frame], "rendered camera frame"),
        (_GT_COLOURS[gt], "ground-truth classes"),
        (colours[lab], f"simulated over-segmentation ({space.n_labels} labels)"),
        (ref_img, "refined labels (epsilon = 0.8)"),
    ]
    for ax, (img, title) in zip(axes, panels, strict=True):
        ax.imshow(img, interpolation="nearest")
        ax.set_title(title, fontsize=10)
        ax.axis("off")
    _legend(axes[1], _GT_COLOURS, CLASS_NAMES, "class")
    _legend(axes[2], colours, space.names, "label (shades of its class; noise: bright)", 3)
    _legend(
        axes[3],
        list(palette) + [_DISCARDED],
        names + ["discarded (entropy > epsilon)"],
        "refined label",
    )
    fig.suptitle(
        f"Experiment {result['experiment']}: frame {frame}, over-segmentation and its "
        f"refinement from per-terrain demonstrations",
        fontsize=11,
    )
    fig.subplots_adjust(left=0.01, right=0.99, top=0.88, bottom=0.27, wspace=0.05)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run(
    out_dir: str | Path,
    seed: int = 0,
    frames: int = 80,
    size: tuple[int, int] = (320, 240),
    n_segments: int = 500,
    experiments: tuple[int, ...] = (1, 2, 3),
    figures: bool = True,
) -> dict[int, dict[str, Any]]:
    """Run the simulator experiments and write their tables and figures.

    Args:
        out_dir: Output folder (created).
        seed: Seed of the simulator (experiment ``e`` uses ``seed + e``).
        frames: Number of rendered frames along the drive.
        size: Image ``(width, height)``.
        n_segments: SLIC superpixels per frame.
        experiments: Which experiments to run.
        figures: Write the PNG figures.

    Returns:
        Per experiment: ``evidence``, ``entropy`` and ``counts`` tables (lists of row
        dicts), the refinement and summary figures.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    drive = prepare_drive(frames, size)
    results = {}
    summary = [
        "# Perception simulator experiments",
        "",
        f"seed {seed}, {len(drive['gt'])} frames at {size[0]}x{size[1]}, "
        f"{n_segments} superpixels, epsilon {EPSILON}, range {MAX_RANGE} m",
        "",
    ]
    for e in experiments:
        res = run_experiment(e, drive, seed + e, n_segments)
        results[e] = res
        write_table(res["evidence"], out / f"exp{e}_evidence", f"Experiment {e}: evidence")
        write_table(res["entropy"], out / f"exp{e}_entropy", f"Experiment {e}: entropy")
        write_table(res["counts"], out / f"exp{e}_counts", f"Experiment {e}: label counts")
        if figures:
            _write_figure(res, drive, len(drive["gt"]) // 3, out / f"exp{e}_frame.png")
        summary += [
            f"## Experiment {e}",
            "",
            f"- refined terrain pixels equal to ground truth: "
            f"{res['terrain_pixel_accuracy_vs_gt']:.4f} (to the superpixel majority class: "
            f"{res['terrain_pixel_accuracy_vs_majority']:.4f})",
            f"- simulated labels: H(S|T) = {res['over_entropy']:.3f} bits, "
            f"H(T|S) = {res['under_entropy']:.3f} bits",
            "",
        ]
        summary += (out / f"exp{e}_counts.md").read_text().splitlines()[2:] + [""]
    (out / "summary.md").write_text("\n".join(summary) + "\n")
    return results


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="results/perception_sim", help="output folder")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--frames", type=int, default=80, help="rendered frames along the drive")
    p.add_argument("--size", default="320x240", help="image size WIDTHxHEIGHT")
    p.add_argument("--segments", type=int, default=500, help="SLIC superpixels per frame")
    args = p.parse_args(argv)
    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        p.error(f"--size must be WIDTHxHEIGHT, got {args.size!r}")
    if args.frames < 2:
        p.error("--frames must be at least 2")
    t0 = time.perf_counter()
    results = run(
        args.out, seed=args.seed, frames=args.frames, size=(w, h), n_segments=args.segments
    )
    print_summary(results)
    print(f"wrote {args.out} in {time.perf_counter() - t0:.1f} s")
    return 0


def print_summary(results: dict[int, dict[str, Any]]) -> None:
    """Print each experiment's label counts, noisy-label decisions and pixel accuracy."""
    for e, res in results.items():
        print(f"Experiment {e}:")
        for row in res["counts"]:
            print("  " + ", ".join(f"{k}={v}" for k, v in row.items()))
        noisy = [r for r in res["entropy"] if str(r["label"]).startswith("noise")]
        for r in noisy:
            print(f"  {r['label']}: entropy {r['entropy']} -> {r['decision']}")
        print(
            f"  refined terrain pixels == ground truth: {res['terrain_pixel_accuracy_vs_gt']:.4f}"
        )


if __name__ == "__main__":
    sys.exit(main())
