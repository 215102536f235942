"""``rabrl check``: the plan monitor (§11.3) on a path from any planner.

    rabrl check SCENARIO --path PATH.csv [--epsilon 0.01] [--alpha 0.1] [--beta 0.3]

``PATH.csv`` has a header: ``row,col`` (cells) or ``x,y`` (poses in metres, any further columns
such as ``yaw`` ignored), one pose per line. Fits the exact posterior on the scenario's
demonstrations and prints, before the path is executed, the poses on terrain the entropy rule
calls uncertain, the poses on cells perception never observed (all-zero features, when the map
has any), the path's cost distribution (mean, 90 % interval, CVaR) and a verdict.
``--strict`` exits with status 1 when the verdict is a warning.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from rabrl_jax.cli.args import allow_number_lists


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "check",
        help="monitor a planned path: uncertain terrain, cost distribution (§11.3)",
        description=(
            "Check a path (cells or poses in metres, CSV) against the exact posterior of the "
            "scenario's demonstrations before it is executed."
        ),
    )
    p.add_argument("scenario", help="scenario .yaml, folder, or built-in name")
    p.add_argument("--path", required=True, help="CSV with a row,col or x,y header")
    p.add_argument("--epsilon", type=float, default=0.01, help="acceptable risk (0.01)")
    p.add_argument("--alpha", type=float, default=0.1, help="CVaR level (0.1)")
    p.add_argument("--beta", type=float, default=0.3, help="demonstrator confidence (0.3)")
    p.add_argument("--values", default="-2,-1,0,1", help="the value set W (-2,-1,0,1)")
    p.add_argument("--strict", action="store_true", help="exit 1 when the verdict is a warning")
    allow_number_lists(p)
    p.set_defaults(run=run)


def read_path_csv(path) -> tuple[np.ndarray, str]:
    """``(array [T, 2], units)`` from a CSV with a ``row,col`` or ``x,y`` header.

    Raises:
      FileNotFoundError: when the file does not exist.
      ValueError: naming the file and line on a bad header or a non-numeric value.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"path file not found: {p}")
    with open(p, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise ValueError(f"{p}: empty file")
    head = [h.strip().lower() for h in rows[0]]
    if head[:2] == ["row", "col"]:
        units, cast = "cells", int
    elif head[:2] == ["x", "y"]:
        units, cast = "metres", float
    else:
        raise ValueError(f"{p}: the header must start with row,col (cells) or x,y (metres)")
    out = []
    for i, r in enumerate(rows[1:], start=2):
        if not r or not "".join(r).strip():
            continue
        try:
            out.append([cast(r[0]), cast(r[1])])
        except (ValueError, IndexError):
            raise ValueError(f"{p}: line {i}: expected two numbers, got {r!r}") from None
    if not out:
        raise ValueError(f"{p}: no poses")
    return np.array(out), units


def run(args) -> int:
    from rabrl_jax.nav.costmap import unobserved
    from rabrl_jax.nav.monitor import monitor_plan
    from rabrl_jax.scenarios import load_scenario

    from .fit import parse_values
    from .plan import fit_posterior

    if not (0.0 <= args.epsilon <= 1.0):
        raise ValueError(f"--epsilon must be in [0, 1], got {args.epsilon}")
    if not (0.0 < args.alpha <= 1.0):
        raise ValueError(f"--alpha must be in (0, 1], got {args.alpha}")
    scen = load_scenario(args.scenario)
    path, units = read_path_csv(args.path)
    post = fit_posterior(scen, beta=args.beta, values=parse_values(args.values))
    unseen = unobserved(scen.mdp)  # passable cells with no terrain evidence (all-zero features)
    rep = monitor_plan(
        scen.mdp,
        post,
        path,
        epsilon=args.epsilon,
        alpha=args.alpha,
        observed=~unseen if unseen.any() else None,
        units=units,
        feature_names=scen.terrains,
    )
    print(f"rabrl check {scen.name}: {args.path} ({units}), epsilon={args.epsilon:g}")
    print(rep.summary)
    return 1 if (args.strict and not rep.ok) else 0
