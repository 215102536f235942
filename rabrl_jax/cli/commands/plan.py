"""``rabrl plan``: a least-cost path on a fitted costmap (§7), or a risk-aware plan over the
posterior (§11.1).

    rabrl plan SCENARIO --start R,C --goal R,C [--costmap fit-<name>/costmap.yaml] [--out P.csv]
    rabrl plan SCENARIO --start R,C --goal R,C --risk cvar --alpha 0.1 [--lam 0] [--beta 0.3]

Prints the path's length in metres, its cost and (when the scenario names a dangerous terrain)
its risk (3.15); ``--out`` writes the cells as ``row,col`` CSV and ``--figure`` draws the path
over the costmap (metres, colour bar, legend). With ``--risk cvar`` the exact posterior is fitted
on the scenario's demonstrations (modified uniform prior) and the path minimises
``lam E[C] + (1 - lam) CVaR_alpha[C]`` (:func:`rabrl_jax.cvar_plan`); the figure then shows
the posterior-mean costmap.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from rabrl_jax.cli.args import (
    allow_number_lists,
    check_not_input,
    check_out_file,
    figure_path,
    options_only_with,
)
from rabrl_jax.cli.shared import (
    DEFAULT_BETA,
    DEFAULT_VALUES,
    PRIORS,
    add_model_options,
    add_progress_option,
    cell_centres,
    check_alpha,
    fit_posterior,
    model_from_args,
    note,
    parse_cell,
    write_path_csv,
)


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "plan",
        help="least-cost path on a fitted costmap, or a CVaR plan over the posterior",
        description=(
            "Plan from --start to --goal on a costmap written by 'rabrl fit' (--risk entropy, "
            "the default), or minimise lam E[C] + (1 - lam) CVaR_alpha[C] of the path's cost "
            "over the exact posterior (--risk cvar)."
        ),
    )
    cvar_only = " (--risk cvar only)"
    g = add_model_options(p, defaults=False, only=cvar_only)
    g.add_argument(
        "--alpha", type=float, default=None, help="CVaR level in (0, 1] (0.1)" + cvar_only
    )
    g.add_argument(
        "--lam", type=float, default=None, help="weight of the mean cost (0)" + cvar_only
    )
    p.add_argument("--start", required=True, help="start cell R,C")
    p.add_argument("--goal", required=True, help="goal cell R,C")
    p.add_argument(
        "--risk",
        choices=("entropy", "cvar"),
        default="entropy",
        help="entropy: plan on the fitted costmap (default); cvar: CVaR over the posterior",
    )
    p.add_argument(
        "--costmap", default=None, help="costmap YAML (default fit-<scenario>/costmap.yaml)"
    )
    p.add_argument("--out", default=None, help="write the path cells to this CSV")
    p.add_argument(
        "--figure", default=None, help="draw the path over the costmap (a .png, or a folder)"
    )
    add_progress_option(p)
    allow_number_lists(p)
    p.set_defaults(run=run)


def draw_plan(
    path,
    mdp,
    cost,
    paths,
    *,
    title: str,
    cbar_label: str,
    unknown=None,
    danger=None,
    danger_label: str = "dangerous terrain",
    markers=None,
) -> Path:
    """Draw paths over a costmap in metres, with a colour bar and a legend; write a PNG.

    Args:
      path: the PNG file.
      mdp: the grid (shape, resolution, origin).
      cost: ``[H, W]`` costs (``inf`` obstacles, drawn dark grey).
      paths: a list of ``(cells [T, 2], label, colour)``.
      title: the figure title.
      cbar_label: the colour bar's label (with units).
      unknown: optional ``[H, W]`` bool: unknown cells, drawn light grey whatever their cost
        (NaN costs are unknown too).
      danger: optional ``[H, W]`` bool, outlined.
      markers: optional list of ``((row, col), marker, colour, label)``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    H, W = mdp.shape
    x0, y0 = mdp.origin
    res = mdp.resolution
    extent = (x0, x0 + W * res, y0, y0 + H * res)
    c = np.asarray(cost, np.float64)
    unk = np.isnan(c) if unknown is None else (np.asarray(unknown, bool) | np.isnan(c))
    obstacle = np.isinf(c) & ~unk
    shown = np.ma.masked_array(np.where(np.isfinite(c), c, 0.0), mask=unk | obstacle)
    aspect = W / max(H, 1)
    fig, ax = plt.subplots(figsize=(min(2.2 + 4.0 * aspect, 14.0), 5.0))
    im = ax.imshow(shown, origin="lower", extent=extent, cmap="viridis", interpolation="nearest")
    greys = np.ma.masked_array(np.where(unk, 1, 0), mask=~(unk | obstacle))
    ax.imshow(
        greys,
        origin="lower",
        extent=extent,
        cmap=ListedColormap(["0.3", "0.75"]),
        vmin=0,
        vmax=1,
        interpolation="nearest",
    )
    cb = fig.colorbar(im, ax=ax, fraction=0.04, pad=0.02)
    cb.set_label(cbar_label)
    handles = [Patch(facecolor="0.3", label="obstacle")]
    if unk.any():
        handles.append(Patch(facecolor="0.75", label="unknown (never observed)"))
    if danger is not None and np.any(danger):
        xs = np.linspace(x0 + res / 2, x0 + (W - 0.5) * res, W)
        ys = np.linspace(y0 + res / 2, y0 + (H - 0.5) * res, H)
        ax.contour(xs, ys, danger.astype(float), levels=[0.5], colors="saddlebrown", linewidths=1.2)
        handles.append(Line2D([], [], color="saddlebrown", lw=1.2, label=danger_label))
    for cells, label, colour in paths:
        xy = cell_centres(mdp, cells)
        (ln,) = ax.plot(xy[:, 0], xy[:, 1], "-", color=colour, lw=1.8, label=label)
        handles.append(ln)
    for cell, mk, colour, label in markers or []:
        xy = cell_centres(mdp, [cell])[0]
        (pt,) = ax.plot(xy[0], xy[1], mk, color=colour, ms=8, mec="black", label=label)
        handles.append(pt)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title, fontsize=10)
    ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(0.0, -0.12), ncol=3)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def _danger_mask(scen):
    if scen.dangerous is None:
        return None
    return scen.mdp.features_np[..., scen.dangerous_index] >= 0.5


def _metres(mdp, cell) -> str:
    x, y = cell_centres(mdp, [cell])[0]
    return f"({x:.1f}, {y:.1f}) m"


CVAR_DEFAULTS = {
    "alpha": 0.1,
    "lam": 0.0,
    "beta": DEFAULT_BETA,
    "values": DEFAULT_VALUES,
    "prior": PRIORS[0],
}
"""The options of ``--risk cvar`` and their defaults (``None`` on the parser, so that giving one
without ``--risk cvar`` is refused rather than silently ignored)."""


def run(args) -> int:
    from rabrl_jax.engine.validation import check_cell
    from rabrl_jax.nav import metrics
    from rabrl_jax.scenarios import load_scenario

    start = parse_cell(args.start, "start")
    goal = parse_cell(args.goal, "goal")
    figure = _check_options(args)
    scen = load_scenario(args.scenario)
    if args.out:
        check_not_input([args.out], scen, "--out")
    if figure:
        check_not_input([figure], scen, "--figure")
    mdp = scen.mdp
    start = check_cell(mdp, start, "--start")
    goal = check_cell(mdp, goal, "--goal")
    if args.risk == "cvar":
        cells, line, cost, unknown, cbar, label = _cvar_mode(args, scen, start, goal)
    else:
        cells, line, cost, unknown, cbar, label = _costmap_mode(args, scen, start, goal)
    if scen.dangerous is not None:
        r = metrics.risk(cells, mdp.features_np, scen.dangerous_index)
        line += f", risk ({scen.dangerous}) {r:.3f}"
    print(line)
    if args.out:
        print(f"wrote {write_path_csv(args.out, cells)}")
    if figure:
        fig = draw_plan(
            figure,
            mdp,
            cost,
            [(cells, label, "red")],
            title=(
                f"rabrl plan {scen.name} ({args.risk}): {_metres(mdp, start)} -> "
                f"{_metres(mdp, goal)}\ncells {start} -> {goal} (row, col)"
            ),
            cbar_label=cbar,
            unknown=unknown,
            danger=_danger_mask(scen),
            danger_label=f"{scen.dangerous} (true map)" if scen.dangerous else "",
            markers=[(start, "o", "white", "start"), (goal, "^", "white", "goal")],
        )
        print(f"wrote {fig}")
    return 0


def _check_options(args) -> Path | None:
    """Refuses CVaR options without ``--risk cvar``, fills and checks their defaults, checks
    the outputs; returns the figure's file."""
    options_only_with(
        args, CVAR_DEFAULTS, args.risk == "cvar", "--risk cvar",
        " (the default plan uses the costmap of 'rabrl fit'; set beta and the values there)",
    )  # fmt: skip
    if args.risk == "cvar" and args.costmap is not None:  # it was ignored, silently
        raise ValueError(
            "--costmap only applies with --risk entropy: the CVaR plan fits the posterior of "
            "the scenario itself (set --beta, --values, --prior)"
        )
    if args.risk == "cvar":
        args.model = model_from_args(args)
        check_alpha(args.alpha)
        if not (0.0 <= args.lam <= 1.0):
            raise ValueError(f"--lam must be in [0, 1], got {args.lam}")
    if args.out:
        check_out_file(args.out, suffixes=(".csv",))
    if args.figure:
        return figure_path(args.figure, "plan.png")
    return None


def _cvar_mode(args, scen, start, goal):
    """The CVaR plan over the fitted posterior (§11.1).

    Returns:
      ``(cells [T, 2], summary line, posterior-mean cost [H, W], unknown [H, W] or None,
      colour-bar label, path label)``.
    """
    from rabrl_jax.nav import metrics
    from rabrl_jax.nav.costmap import costmaps, unobserved
    from rabrl_jax.nav.cvar_planner import cvar_plan

    mdp = scen.mdp
    post = fit_posterior(scen, args.model, args=args)
    unseen = unobserved(mdp)  # no terrain evidence: priced at min(w) (§7)
    unseen = unseen if unseen.any() else None
    note(args, f"CVaR plan (alpha {args.alpha:g}) over the posterior's support ...")
    res = cvar_plan(mdp, post, start, goal, alpha=args.alpha, lam=args.lam, unknown=unseen)
    cells = res.path
    line = (
        f"rabrl plan {scen.name} (cvar, alpha={args.alpha:g}, lam={args.lam:g}): "
        f"{len(cells)} cells from {start} to {goal}, "
        f"{metrics.path_length(cells, mdp.resolution):.2f} m, E[C] {res.expected_cost:.2f}, "
        f"CVaR {res.cvar:.2f} (LP bound {res.lp_bound:.2f}, flow share {res.flow_share:.2f}, "
        f"{len(res.costs)} weight vectors, dropped mass {res.dropped_mass:.1e})"
    )
    w, p = res.weights, res.costs[:, 1]
    maps = costmaps(mdp, w, reference=res.reference, unknown=unseen)  # [K, H, W]
    cost = np.tensordot(p, maps, 1)
    cbar = "posterior-mean traversal cost per straight move (c_min = 1)"
    label = f"CVaR plan, alpha = {args.alpha:g}"
    return cells, line, cost, unseen, cbar, label


def _check_costmap(ypath: Path, cm, mdp, start, goal) -> None:
    """Refuse a costmap of another map, and a start or goal it cannot be planned from."""
    if cm.shape != mdp.shape:
        raise ValueError(
            f"the costmap {ypath} is {cm.shape[0]}x{cm.shape[1]} but the scenario map is "
            f"{mdp.shape[0]}x{mdp.shape[1]}"
        )
    if not math.isclose(cm.resolution, mdp.resolution, rel_tol=1e-6):
        raise ValueError(
            f"the costmap {ypath} has resolution {cm.resolution:g} m but the scenario map "
            f"{mdp.resolution:g} m"
        )
    if not np.allclose(cm.origin, mdp.origin, rtol=0.0, atol=1e-6 * mdp.resolution):
        o1 = ", ".join(f"{v:g}" for v in cm.origin)
        o2 = ", ".join(f"{v:g}" for v in mdp.origin)
        raise ValueError(
            f"the costmap {ypath} has origin ({o1}) but the scenario map ({o2}): "
            "a costmap of another map?"
        )
    from rabrl_jax.nav.costmap_files import read_yaml_mapping

    lowest = float(cm.cost[np.isfinite(cm.cost)].min(initial=np.inf))
    if cm.mode == "raw":  # the cost of pixel 0, whether or not a cell has it
        lowest = min(lowest, float(read_yaml_mapping(ypath, "").get("cost_min", 1.0)))
    if lowest <= 0:
        raise ValueError(
            f"the costmap {ypath} has costs down to {lowest:g} (a planner needs positive "
            "costs): a layer of values, such as costmap_uncertainty, not a traversal costmap?"
        )
    for name, cell in (("--start", start), ("--goal", goal)):
        if np.isfinite(cm.cost[cell]):
            continue
        what = "an unknown cell that it gives no cost" if cm.unknown[cell] else "an obstacle"
        raise ValueError(f"{name} {cell} is on {what} in the costmap {ypath}")


def _costmap_mode(args, scen, start, goal):
    """The least-cost path on the costmap of ``rabrl fit`` (§7), after checking it fits the map.

    Returns:
      ``(cells [T, 2], summary line, cost [H, W], unknown [H, W], colour-bar label,
      path label)``.
    """
    from rabrl_jax.nav import metrics
    from rabrl_jax.nav.costmap_files import load_costmap
    from rabrl_jax.nav.planning import path_cost, plan

    mdp = scen.mdp
    ypath = Path(args.costmap or f"fit-{scen.name}/costmap.yaml")
    if not ypath.is_file():
        raise FileNotFoundError(
            f"costmap not found: {ypath} (run 'rabrl fit {args.scenario}' or pass --costmap)"
        )
    cm = load_costmap(ypath)
    _check_costmap(ypath, cm, mdp, start, goal)
    cells = plan(cm, start, goal)
    length = metrics.path_length(cells, mdp.resolution)
    line = (
        f"rabrl plan {scen.name}: {len(cells)} cells from {start} to {goal}, "
        f"{length:.2f} m, cost {path_cost(cm, cells):.2f} (costmap {ypath}, read in mode "
        f"{cm.mode})"
    )
    return (
        cells,
        line,
        cm.cost,
        cm.unknown,
        f"traversal cost per straight move ({ypath.name})",
        "least-cost path",
    )
