"""``python -m rabrl_jax.experiments.pipeline``: the rendered pipeline from the shell."""

from __future__ import annotations

import argparse
from dataclasses import replace

from rabrl_jax.experiments.pipeline.config import BETA, default_config
from rabrl_jax.experiments.pipeline.rendered import run
from rabrl_jax.experiments.pipeline.report import print_summary

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    p = argparse.ArgumentParser(description="The combined pipeline on the rendered drive.")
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
