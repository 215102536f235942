"""``rabrl check``: the plan monitor (§11.3) on a path from any planner.

    rabrl check SCENARIO --path PATH.csv [--epsilon 0.01] [--alpha 0.1] [--beta 0.3]

``PATH.csv`` is a track file (:mod:`rabrl_jax.scenarios.tracks`, the format of a scenario's
demonstrations): a header naming ``row,col`` (cells) or ``x,y`` (poses in metres, further
columns such as ``yaw`` ignored), one cell or pose a line. Checks the path on the map, fits the
exact posterior on the scenario's demonstrations and prints, before the path is executed, the
cells on terrain the entropy rule calls uncertain, the cells perception never observed
(all-zero features, when the map has any), the path's cost distribution (mean, 90 % interval,
CVaR) and a verdict. ``--strict`` exits with status 1 when the verdict is a warning.
"""

from __future__ import annotations

import numpy as np

from rabrl_jax.cli.args import allow_number_lists
from rabrl_jax.cli.shared import (
    add_model_options,
    add_progress_option,
    check_alpha,
    check_epsilon,
    fit_posterior,
    model_from_args,
    note,
)


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "check",
        help="monitor a planned path: uncertain terrain, cost distribution (§11.3)",
        description=(
            "Check a path (cells or poses in metres, CSV) against the exact posterior of the "
            "scenario's demonstrations before it is executed."
        ),
    )
    g = add_model_options(p)
    g.add_argument(
        "--epsilon",
        type=float,
        default=0.01,
        help="acceptable risk of the entropy rule: a terrain is uncertain when its "
        "normalised entropy is >= 1 - epsilon (0.01)",
    )
    p.add_argument(
        "--path", required=True, help="CSV with a row,col or x,y header (any further columns)"
    )
    p.add_argument("--alpha", type=float, default=0.1, help="CVaR level in (0, 1] (0.1)")
    p.add_argument("--strict", action="store_true", help="exit 1 when the verdict is a warning")
    add_progress_option(p)
    allow_number_lists(p)
    p.set_defaults(run=run)


def path_cells(track, mdp) -> np.ndarray:
    """``[T, 2]`` cells of a track on ``mdp`` (poses in metres converted as the monitor does,
    §1), every one on the map and passable, every step a move of the grid (a repeated cell
    too: the monitor allows a stay).

    Raises:
      ValueError: naming the file (and the line of a bad cell).
    """
    from rabrl_jax.engine.demonstrations import Demonstration
    from rabrl_jax.engine.validation import check_cell

    if track.units == "metres":
        try:
            return Demonstration.from_poses(
                track.values,
                resolution=mdp.resolution,
                origin=mdp.origin,
                shape=mdp.shape,
                connectivity=mdp.connectivity,
                passable=mdp.passable_np,
            ).cells
        except ValueError as e:
            raise ValueError(f"{track.path}: {e}") from None
    cells = track.cells
    for k, (cell, line) in enumerate(zip(cells, track.lines, strict=True)):
        check_cell(mdp, cell, f"{track.path}: line {line}: path cell {k}")
    step = np.abs(np.diff(cells, axis=0))
    most = 1 if mdp.connectivity == 8 else 0
    bad = np.nonzero((step.max(-1, initial=0) > 1) | (step.min(-1, initial=0) > most))[0]
    if bad.size:
        k = int(bad[0])
        a, b = (tuple(int(v) for v in cells[i]) for i in (k, k + 1))
        raise ValueError(
            f"{track.path}: line {track.lines[k + 1]}: path step {k} from {a} to {b} is not a "
            f"move of this {mdp.connectivity}-connected grid"
        )
    return cells


def run(args) -> int:
    from rabrl_jax.nav.costmap import unobserved
    from rabrl_jax.nav.monitor import monitor_plan
    from rabrl_jax.scenarios import load_scenario
    from rabrl_jax.scenarios.tracks import read_track

    model = model_from_args(args)
    check_epsilon(args.epsilon)
    check_alpha(args.alpha)
    track = read_track(args.path)
    scen = load_scenario(args.scenario)
    cells = path_cells(track, scen.mdp)
    post = fit_posterior(scen, model, args=args)
    note(args, "the path's cost distribution over the posterior ...")
    unseen = unobserved(scen.mdp)  # passable cells with no terrain evidence (all-zero features)
    rep = monitor_plan(
        scen.mdp,
        post,
        cells,
        epsilon=args.epsilon,
        alpha=args.alpha,
        unknown=unseen if unseen.any() else None,
        units="cells",
        feature_names=scen.terrains,
    )
    entries = "cells" if track.units == "cells" else "poses (x, y in metres)"
    print(
        f"rabrl check {scen.name}: {args.path}: {len(track.values)} {entries} -> "
        f"{len(cells)} cells, epsilon={args.epsilon:g}"
    )
    print(rep.summary)
    return 1 if (args.strict and not rep.ok) else 0
