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

import csv
import math
from pathlib import Path

import numpy as np

from rabrl_jax.cli.args import allow_number_lists, check_out_file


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
    p.add_argument("scenario", help="scenario .yaml, folder, or built-in name")
    p.add_argument("--start", required=True, help="start cell R,C")
    p.add_argument("--goal", required=True, help="goal cell R,C")
    p.add_argument(
        "--risk",
        choices=("entropy", "cvar"),
        default="entropy",
        help="entropy: plan on the fitted costmap (default); cvar: CVaR over the posterior",
    )
    cvar_only = " (--risk cvar only)"
    p.add_argument(
        "--alpha", type=float, default=None, help="CVaR level in (0, 1] (0.1)" + cvar_only
    )
    p.add_argument(
        "--lam", type=float, default=None, help="weight of the mean cost (0)" + cvar_only
    )
    p.add_argument(
        "--beta", type=float, default=None, help="demonstrator confidence (0.3)" + cvar_only
    )
    p.add_argument("--values", default=None, help="the value set W (-2,-1,0,1)" + cvar_only)
    p.add_argument(
        "--costmap", default=None, help="costmap YAML (default fit-<scenario>/costmap.yaml)"
    )
    p.add_argument("--out", default=None, help="write the path cells to this CSV")
    p.add_argument("--figure", default=None, help="draw the path over the costmap (PNG)")
    allow_number_lists(p)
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


def fit_posterior(scen, *, beta: float, values, step_cost: float | None = None):
    """The exact posterior of a scenario's demonstrations (modified uniform prior, §3-4).

    Raises:
      ValueError: on a bad ``beta`` or a scenario without demonstrations.
    """
    import rabrl_jax as rj

    if not (math.isfinite(beta) and beta >= 0):
        raise ValueError(f"--beta must be >= 0, got {beta}")
    if not scen.demos:
        raise ValueError(f"the scenario {scen.name} has no demonstrations to fit")
    space = rj.RewardSpace(values, scen.mdp.num_features)
    return rj.discrete_posterior(
        scen.mdp,
        list(scen.demos),
        space,
        beta=beta,
        prior=rj.priors.modified_uniform(),
        step_cost=step_cost,
    )


def write_path_csv(path, cells) -> Path:
    """Write ``[T, 2]`` cells as a ``row,col`` CSV with a header."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["row", "col"])
        w.writerows(np.asarray(cells).tolist())
    return out


def cell_centres(mdp, cells) -> np.ndarray:
    """``[T, 2]`` cells -> ``[T, 2]`` ``(x, y)`` of the cell centres in metres."""
    c = np.asarray(cells, np.float64).reshape(-1, 2)
    x0, y0 = mdp.origin
    return np.stack(
        [x0 + (c[:, 1] + 0.5) * mdp.resolution, y0 + (c[:, 0] + 0.5) * mdp.resolution], 1
    )


def draw_plan(
    path,
    mdp,
    cost,
    paths,
    *,
    title: str,
    cbar_label: str,
    danger=None,
    danger_label: str = "dangerous terrain",
    markers=None,
) -> Path:
    """Draw paths over a costmap in metres, with a colour bar and a legend; write a PNG.

    Args:
      path: the PNG file.
      mdp: the grid (shape, resolution, origin).
      cost: ``[H, W]`` costs (``inf`` obstacles, NaN unknown, both drawn grey).
      paths: a list of ``(cells [T, 2], label, colour)``.
      title: the figure title.
      cbar_label: the colour bar's label (with units).
      danger: optional ``[H, W]`` bool, outlined.
      markers: optional list of ``((row, col), marker, colour, label)``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    H, W = mdp.shape
    x0, y0 = mdp.origin
    res = mdp.resolution
    extent = (x0, x0 + W * res, y0, y0 + H * res)
    c = np.asarray(cost, np.float64)
    shown = np.ma.masked_invalid(np.where(np.isfinite(c), c, np.nan))
    aspect = W / max(H, 1)
    fig, ax = plt.subplots(figsize=(min(2.2 + 4.0 * aspect, 14.0), 5.0))
    cmap = matplotlib.colormaps["viridis"].with_extremes(bad="0.55")
    im = ax.imshow(shown, origin="lower", extent=extent, cmap=cmap, interpolation="nearest")
    cb = fig.colorbar(im, ax=ax, fraction=0.04, pad=0.02)
    cb.set_label(cbar_label)
    handles = [Patch(facecolor="0.55", label="obstacle / unknown")]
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


CVAR_DEFAULTS = {"alpha": 0.1, "lam": 0.0, "beta": 0.3, "values": "-2,-1,0,1"}
"""The options of ``--risk cvar`` and their defaults (``None`` on the parser, so that giving one
without ``--risk cvar`` is refused rather than silently ignored)."""


def run(args) -> int:
    from rabrl_jax.nav import metrics
    from rabrl_jax.scenarios import load_scenario

    start = parse_cell(args.start, "start")
    goal = parse_cell(args.goal, "goal")
    _check_options(args)
    scen = load_scenario(args.scenario)
    mdp = scen.mdp
    if args.risk == "cvar":
        cells, line, cost, cbar, label = _cvar_mode(args, scen, start, goal)
    else:
        cells, line, cost, cbar, label = _costmap_mode(args, scen, start, goal)
    if scen.dangerous is not None:
        r = metrics.risk(cells, mdp.features_np, scen.dangerous_index)
        line += f", risk ({scen.dangerous}) {r:.3f}"
    print(line)
    if args.out:
        print(f"wrote {write_path_csv(args.out, cells)}")
    if args.figure:
        fig = draw_plan(
            args.figure,
            mdp,
            cost,
            [(cells, label, "red")],
            title=f"rabrl plan {scen.name}: {start} -> {goal} ({args.risk})",
            cbar_label=cbar,
            danger=_danger_mask(scen),
            danger_label=f"{scen.dangerous} (true map)" if scen.dangerous else "",
            markers=[(start, "o", "white", "start"), (goal, "^", "white", "goal")],
        )
        print(f"wrote {fig}")
    return 0


def _check_options(args) -> None:
    """Refuses CVaR options without ``--risk cvar``, fills their defaults, checks the outputs."""
    cvar_options = [f"--{k}" for k in CVAR_DEFAULTS if getattr(args, k) is not None]
    if args.risk != "cvar" and cvar_options:
        raise ValueError(
            f"{', '.join(cvar_options)} only apply with --risk cvar (the default plan uses the "
            "costmap of 'rabrl fit'; set beta and the values there)"
        )
    for k, v in CVAR_DEFAULTS.items():
        if getattr(args, k) is None:
            setattr(args, k, v)
    if args.out:
        check_out_file(args.out)
    if args.figure:
        check_out_file(args.figure, "--figure")


def _cvar_mode(args, scen, start, goal):
    """The CVaR plan over the fitted posterior (§11.1).

    Returns:
      ``(cells [T, 2], summary line, posterior-mean cost [H, W], colour-bar label, path label)``.
    """
    from rabrl_jax.nav import metrics
    from rabrl_jax.nav.costmap import costmap, unobserved
    from rabrl_jax.nav.cvar_planner import cvar_plan

    from .fit import parse_values

    mdp = scen.mdp
    if not (0.0 < args.alpha <= 1.0):
        raise ValueError(f"--alpha must be in (0, 1], got {args.alpha}")
    if not (0.0 <= args.lam <= 1.0):
        raise ValueError(f"--lam must be in [0, 1], got {args.lam}")
    post = fit_posterior(scen, beta=args.beta, values=parse_values(args.values))
    unseen = unobserved(mdp)  # no terrain evidence: priced at min(w) (§7)
    unseen = unseen if unseen.any() else None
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
    maps = [costmap(mdp, wk, reference=res.reference, unknown=unseen) for wk in w]
    cost = np.tensordot(p, np.stack(maps), 1)
    cbar = "posterior-mean traversal cost per straight move (c_min = 1)"
    label = f"CVaR plan, alpha = {args.alpha:g}"
    return cells, line, cost, cbar, label


def _costmap_mode(args, scen, start, goal):
    """The least-cost path on the costmap of ``rabrl fit`` (§7), after checking it fits the map.

    Returns:
      ``(cells [T, 2], summary line, cost [H, W], colour-bar label, path label)``.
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
    cells = plan(cm, start, goal)
    length = metrics.path_length(cells, mdp.resolution)
    line = (
        f"rabrl plan {scen.name}: {len(cells)} cells from {start} to {goal}, "
        f"{length:.2f} m, cost {path_cost(cm, cells):.2f}"
    )
    return (
        cells,
        line,
        cm.cost,
        f"traversal cost per straight move ({ypath.name})",
        "least-cost path",
    )
