"""``rabrl show``: what a scenario holds, to find its cells for the other commands.

    rabrl show SCENARIO

Prints the map (size, resolution, origin, obstacles), the terrains and their share of the
passable cells (naming terrains on no cell, and counting passable cells with no terrain, which
the costmaps mark unknown), the demonstrations (cells, start and goal) and the test
start/goal cells that ``rabrl plan SCENARIO --start R,C --goal R,C`` takes.
"""

from __future__ import annotations

import numpy as np

from rabrl_jax.cli.shared import SCENARIO_HELP


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "show",
        help="print a scenario's map, terrains, demonstrations and test cells",
        description=(
            "Print what a scenario holds: map size and resolution, terrains, demonstrations "
            "and the test start/goal cells (for 'rabrl plan --start R,C --goal R,C')."
        ),
    )
    p.add_argument("scenario", help=SCENARIO_HELP)
    p.set_defaults(run=run)


def _cell(c) -> str:
    return f"{int(c[0])},{int(c[1])}"


def run(args) -> int:
    from rabrl_jax.scenarios import load_scenario

    scen = load_scenario(args.scenario)
    mdp = scen.mdp
    H, W = mdp.shape
    pas = mdp.passable_np
    x0, y0 = mdp.origin
    res = mdp.resolution
    print(
        f"scenario {scen.name}: {H} x {W} cells of {res:g} m ({W * res:g} m east x "
        f"{H * res:g} m north, origin ({x0:g}, {y0:g})), {mdp.connectivity}-connected, "
        f"{int((~pas).sum())} obstacle cells"
    )
    phi = mdp.features_np[pas]
    shares = ", ".join(
        f"{t} {float(np.mean(phi[:, i] > 0)):.0%}" for i, t in enumerate(scen.terrains)
    )
    print(f"terrains (share of passable cells where non-zero): {shares}")
    absent = [t for i, t in enumerate(scen.terrains) if not np.any(phi[:, i] != 0)]
    if absent:
        print(f"terrains on no cell (every value 0; check their images): {', '.join(absent)}")
    bare = int(np.sum(~np.any(phi != 0, axis=-1)))
    if bare:
        print(
            f"passable cells with no terrain (every feature 0): {bare}; costmaps mark them "
            "unknown (255) and planners cost them at min(W)"
        )
    if scen.dangerous is not None:
        print(f"dangerous terrain (risk): {scen.dangerous}")
    print(f"demonstrations: {len(scen.demos)}")
    for i, d in enumerate(scen.demos):
        cells = np.asarray(d.cells)
        print(f"  {i}: {len(cells)} cells, {_cell(cells[0])} -> {_cell(cells[-1])}")
    if not scen.tests:
        print("tests: none")
        return 0
    print("tests (row,col; for rabrl plan --start R,C --goal R,C):")
    width = max(len(t.name) for t in scen.tests)
    for t in scen.tests:
        print(f"  {t.name:<{width}}  --start {_cell(t.start)} --goal {_cell(t.goal)}")
    return 0
