"""``rabrl plan``: a least-cost path on a fitted costmap (SPEC 7).

    rabrl plan SCENARIO --start R,C --goal R,C [--costmap fit-<name>/costmap.yaml] [--out P.csv]

Prints the path's length in metres, its cost and (when the scenario names a dangerous terrain)
its risk (3.15); ``--out`` writes the cells as ``row,col`` CSV.
"""

from __future__ import annotations

import csv
from pathlib import Path


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "plan",
        help="least-cost path on a fitted costmap",
        description="Plan from --start to --goal on a costmap written by 'rabrl fit'.",
    )
    p.add_argument("scenario", help="scenario .yaml, folder, or built-in name")
    p.add_argument("--start", required=True, help="start cell R,C")
    p.add_argument("--goal", required=True, help="goal cell R,C")
    p.add_argument(
        "--costmap", default=None, help="costmap YAML (default fit-<scenario>/costmap.yaml)"
    )
    p.add_argument("--out", default=None, help="write the path cells to this CSV")
    p.set_defaults(run=run)


def parse_cell(text: str, name: str) -> tuple[int, int]:
    """``"12,30"`` -> ``(12, 30)``.

    Raises:
      ValueError: on anything but two integers.
    """
    parts = str(text).split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        return int(parts[0]), int(parts[1])
    except ValueError:
        raise ValueError(f"bad --{name} {text!r}: use ROW,COL (two integers)") from None


def run(args) -> int:
    from rabrl_jax.nav import metrics
    from rabrl_jax.nav.costmap import load_costmap
    from rabrl_jax.nav.planning import path_cost, plan
    from rabrl_jax.scenarios import load_scenario

    start = parse_cell(args.start, "start")
    goal = parse_cell(args.goal, "goal")
    scen = load_scenario(args.scenario)
    ypath = Path(args.costmap or f"fit-{scen.name}/costmap.yaml")
    if not ypath.is_file():
        raise FileNotFoundError(
            f"costmap not found: {ypath} (run 'rabrl fit {args.scenario}' or pass --costmap)"
        )
    cm = load_costmap(ypath)
    if cm.shape != scen.mdp.shape:
        raise ValueError(
            f"the costmap {ypath} is {cm.shape[0]}x{cm.shape[1]} but the scenario map is "
            f"{scen.mdp.shape[0]}x{scen.mdp.shape[1]}"
        )
    cells = plan(cm, start, goal)
    length = metrics.path_length(cells, scen.mdp.resolution)
    line = (
        f"rabrl plan {scen.name}: {len(cells)} cells from {start} to {goal}, "
        f"{length:.2f} m, cost {path_cost(cm, cells):.2f}"
    )
    if scen.dangerous is not None:
        r = metrics.risk(cells, scen.mdp.features_np, scen.dangerous_index)
        line += f", risk ({scen.dangerous}) {r:.3f}"
    print(line)
    if args.out:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        with open(out, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["row", "col"])
            w.writerows(cells.tolist())
        print(f"wrote {out}")
    return 0
