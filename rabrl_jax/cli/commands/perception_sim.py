"""``rabrl perception-sim``: the over-segmentation simulator experiments (SPEC 9.3).

Runs :mod:`rabrl_jax.experiments.perception_sim`: render a drive, simulate over-segmentation for the
source's three experiments, project, count traversal evidence, refine, and write the tables
and the figure into ``--out``.
"""

from __future__ import annotations

from rabrl_jax import experiments


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "perception-sim",
        help="run the three over-segmentation simulator experiments (label refinement)",
        description="Render a drive, simulate over-segmentation (SPEC 9.3), refine labels from "
        "per-terrain demonstrations, and write tables and figures.",
    )
    p.add_argument("--out", default="results/perception_sim", help="output folder")
    p.add_argument("--seed", type=int, default=0, help="seed of the drive and the noise (0)")
    p.add_argument("--frames", type=int, default=80, help="rendered frames along the drive")
    p.add_argument("--size", default="320x240", help="image size WIDTHxHEIGHT")
    p.add_argument("--segments", type=int, default=500, help="SLIC superpixels per frame")
    p.set_defaults(run=run)


def run(args) -> int:
    argv = [
        "--out",
        args.out,
        "--seed",
        str(args.seed),
        "--frames",
        str(args.frames),
        "--size",
        args.size,
        "--segments",
        str(args.segments),
    ]
    try:
        return experiments.perception_sim.main(argv)
    except SystemExit as e:  # argparse errors of the script: one line already printed
        return int(e.code or 2)
