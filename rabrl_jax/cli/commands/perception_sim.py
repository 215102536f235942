"""``rabrl perception-sim``: the over-segmentation simulator experiments (§9.3).

Runs :mod:`rabrl_jax.experiments.perception_sim`: render a drive, simulate over-segmentation for the
source's three experiments, project, count traversal evidence, refine, and write the tables
and the figure into ``--out``.
"""

from __future__ import annotations

import time

from rabrl_jax import experiments
from rabrl_jax.cli.args import check_count, check_out_dir
from rabrl_jax.cli.shared import add_progress_option, note


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "perception-sim",
        help="run the three over-segmentation simulator experiments (label refinement)",
        description="Render a drive, simulate over-segmentation (§9.3), refine labels from "
        "per-terrain demonstrations, and write tables and figures.",
    )
    p.add_argument(
        "--out", default="results/perception_sim", help="output folder (results/perception_sim)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the drive and the noise (0)")
    p.add_argument("--frames", type=int, default=80, help="rendered frames along the drive (80)")
    p.add_argument("--size", default="320x240", help="image size WIDTHxHEIGHT (320x240)")
    p.add_argument("--segments", type=int, default=500, help="SLIC superpixels per frame (500)")
    add_progress_option(p)
    p.set_defaults(run=run)


def run(args) -> int:
    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        raise ValueError(f"--size must be WIDTHxHEIGHT, e.g. 320x240, got {args.size!r}") from None
    if w < 16 or h < 16:
        raise ValueError(f"--size must be at least 16x16, got {args.size!r}")
    if args.frames < 2:
        raise ValueError(f"--frames must be at least 2, got {args.frames}")
    if args.segments < 1:
        raise ValueError(f"--segments must be positive, got {args.segments}")
    check_count(args.seed, "--seed", 0)
    check_out_dir(args.out)
    exp = experiments.perception_sim
    note(
        args,
        f"rendering {args.frames} frames of {w}x{h}, then the three over-segmentation "
        f"experiments ({args.segments} superpixels a frame; tens of seconds on an idle "
        "2-core machine) ...",
    )
    t0 = time.perf_counter()
    results = exp.run(
        args.out, seed=args.seed, frames=args.frames, size=(w, h), n_segments=args.segments
    )
    exp.print_summary(results)
    print(f"wrote tables and figures to {args.out} in {time.perf_counter() - t0:.1f} s")
    return 0
