"""``rabrl query``: where should the next demonstration be? (§11.2)

    rabrl query SCENARIO [--top 5] [--samples 64] [--seed 0] [--epsilon 0.01] [--figure F.png]

Fits the exact posterior on the scenario's demonstrations, proposes a grid of start/goal pairs
on passable cells (``--points`` per side), ranks them by the expected drop in normalised
marginal entropy of the features the entropy rule flags (all features if none is flagged), prints
the ranking and draws the top queries, with a few simulated demonstrations each, on the
terrain map (default ``query-<scenario>.png``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rabrl_jax.cli.args import allow_number_lists, check_not_input, figure_path
from rabrl_jax.cli.shared import (
    add_model_options,
    add_progress_option,
    cell_centres,
    check_epsilon,
    fit_posterior,
    model_from_args,
    note,
)

MAX_DRAWN = 10
"""The most queries the figure draws (more arrows are unreadable); the table lists --top."""
NOISE_SE = 2.0
"""A gain within this many Monte Carlo standard errors of 0 is reported as noise."""


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "query",
        help="rank candidate demonstrations by expected information gain (§11.2)",
        description=(
            "Rank a grid of start/goal pairs by the expected information gain of a "
            "demonstration there, print the ranking and draw the top queries."
        ),
    )
    g = add_model_options(p)
    g.add_argument(
        "--epsilon",
        type=float,
        default=0.01,
        help="acceptable risk of the entropy rule: the score counts terrains whose "
        "normalised entropy is >= 1 - epsilon (0.01)",
    )
    p.add_argument("--top", type=int, default=5, help="queries to print (5)")
    p.add_argument("--samples", type=int, default=64, help="Monte Carlo draws per query (64)")
    p.add_argument("--points", type=int, default=3, help="candidate cells per side (3)")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed (0)")
    p.add_argument(
        "--figure",
        default=None,
        help=f"PNG of the top {MAX_DRAWN} at most (default query-<scenario>.png; a folder "
        "gets that name inside)",
    )
    add_progress_option(p)
    allow_number_lists(p)
    p.set_defaults(run=run)


def draw_queries(path, scen, queries, feature_names, scored) -> Path:
    """The terrain map (dominant terrain per cell, obstacles black) with the queries as
    numbered start -> goal arrows and their simulated demonstrations, axes in metres."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    mdp = scen.mdp
    H, W = mdp.shape
    x0, y0 = mdp.origin
    res = mdp.resolution
    phi = mdp.features_np
    lab = np.where(phi.max(-1) > 0, np.argmax(phi, -1), -1)
    lab = np.where(mdp.passable_np, lab, -2)
    D = mdp.num_features
    base = ["#8fcf6a", "#9a9a9a", "#8b5a2b", "#6fa8dc", "#e6c35c", "#c27ba0", "#76a5af"]
    colours = ["black", "white"] + [base[i % len(base)] for i in range(D)]
    fig, ax = plt.subplots(figsize=(min(2.2 + 4.0 * W / max(H, 1), 14.0), 5.2))
    ax.imshow(
        lab + 2,
        origin="lower",
        extent=(x0, x0 + W * res, y0, y0 + H * res),
        cmap=ListedColormap(colours),
        vmin=0,
        vmax=len(colours) - 1,
        interpolation="nearest",
    )
    handles = [Patch(facecolor="black", label="obstacle")]
    handles += [Patch(facecolor=colours[i + 2], label=feature_names[i]) for i in range(D)]
    for rank, q in enumerate(queries, start=1):
        colour = f"C{(rank - 1) % 10}"
        for p in q.paths:
            xy = cell_centres(mdp, p)
            ax.plot(xy[:, 0], xy[:, 1], "-", color=colour, lw=0.8, alpha=0.6)
        s, g = cell_centres(mdp, [q.start])[0], cell_centres(mdp, [q.goal])[0]
        ax.annotate("", xy=g, xytext=s, arrowprops=dict(arrowstyle="->", color=colour, lw=2.0))
        ax.plot(*s, "o", color=colour, ms=6, mec="black", zorder=4)
        # the rank in a badge a little way along the arrow: inside the map (both ends are),
        # clear of the arrowhead, and apart for queries that share a start
        at = s + 0.12 * (g - s)
        ax.text(
            *at,
            f"{rank}",
            color=colour,
            fontsize=9,
            fontweight="bold",
            ha="center",
            va="center",
            zorder=5,
            bbox=dict(boxstyle="circle,pad=0.25", fc="white", ec=colour, lw=1.5),
        )
        handles.append(
            plt.Line2D([], [], color=colour, lw=2, label=f"#{rank}: score {q.score:.3f}")
        )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(
        f"rabrl query {scen.name}: top {len(queries)} demonstration queries "
        f"(score: expected entropy drop of {', '.join(scored)})\n"
        "dot: start, arrow: to the goal, numbered badge: rank; thin lines: simulated demos",
        fontsize=9,
    )
    ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(0.0, -0.12), ncol=4)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def _gain_text(gain: float, se: float) -> str:
    """``0.026±0.004``, with a ``~`` when the gain is within noise of 0."""
    noise = abs(gain) <= NOISE_SE * se
    return f"{'~' if noise else ' '}{gain:.3f}±{se:.3f}"


def _check(args):
    """Every option before any work; returns the model and the figure's file."""
    model = model_from_args(args)
    if args.top < 1:
        raise ValueError(f"--top must be >= 1, got {args.top}")
    if args.samples < 2:
        raise ValueError(f"--samples must be >= 2, got {args.samples}")
    if args.points < 2:
        raise ValueError(f"--points must be >= 2, got {args.points}")
    check_epsilon(args.epsilon)
    return model


def run(args) -> int:
    import jax

    from rabrl_jax.engine.query_ranking import candidate_grid, suggest_demonstrations
    from rabrl_jax.scenarios import load_scenario

    model = _check(args)
    if args.figure is not None:
        figure_path(args.figure, "query.png")  # checked before the scenario is loaded
    scen = load_scenario(args.scenario)
    figure = figure_path(args.figure or f"query-{scen.name}.png", f"query-{scen.name}.png")
    check_not_input([figure], scen, "--figure")
    mdp = scen.mdp
    cands = candidate_grid(mdp, points=args.points)
    if not cands:
        raise ValueError("no pair of connected candidate cells on this map; raise --points")
    post = fit_posterior(scen, model, args=args)
    note(args, f"ranking {len(cands)} candidate queries ({args.samples} draws each) ...")
    ranked = suggest_demonstrations(
        mdp,
        post,
        cands,
        num_samples=args.samples,
        key=jax.random.key(args.seed),
        epsilon=args.epsilon,
    )
    names = list(scen.terrains)
    h = post.entropy()
    flagged = [names[i] for i in np.nonzero(h >= 1.0 - args.epsilon - 1e-12)[0]] or names
    scored = [names.index(n) for n in flagged]
    print(
        f"rabrl query {scen.name}: {len(cands)} candidates, {args.samples} draws each, "
        f"entropy now "
        + ", ".join(f"{n} {v:.3f}" for n, v in zip(names, h, strict=True))
        + f"; score = expected entropy drop of {', '.join(flagged)}"
    )
    if args.top > len(ranked):
        print(f"rabrl query {scen.name}: --top {args.top}: only {len(ranked)} candidates")
    top = ranked[: args.top]
    width = max(14, *(len(n) + 6 for n in names))
    head = f"{'rank':>4}  {'start':>9} {'goal':>9} {'score':>7}  " + " ".join(
        f"{'gain ' + n:>{width}}" for n in names
    )
    print(head + f" {'moves':>6}")
    for i, q in enumerate(top, start=1):
        gains = " ".join(
            f"{_gain_text(g, se):>{width}}" for g, se in zip(q.gain, q.gain_se, strict=True)
        )
        s, g = f"{q.start[0]},{q.start[1]}", f"{q.goal[0]},{q.goal[1]}"
        print(f"{i:>4}  {s:>9} {g:>9} {q.score:7.3f}  {gains} {q.mean_length:6.1f}")
    noisy = [
        i
        for i, q in enumerate(top, start=1)
        if all(abs(q.gain[k]) <= NOISE_SE * q.gain_se[k] for k in scored)
    ]
    print(
        f"gain ± Monte Carlo standard error; ~: within {NOISE_SE:g} standard errors of 0 "
        "(noise: no measurable gain; raise --samples to resolve it)"
        + (f"; ranks {_ranks(noisy)} score within noise of 0" if noisy else "")
    )
    drawn = top[:MAX_DRAWN]
    fig = draw_queries(figure, scen, drawn, names, flagged)
    more = f" (the top {len(drawn)} of {len(top)})" if len(drawn) < len(top) else ""
    print(f"wrote {fig}{more}")
    return 0


def _ranks(ranks: list[int]) -> str:
    """``[1, 2, 3, 5]`` -> ``"1-3, 5"``."""
    runs, start = [], None
    for k, r in enumerate(ranks):
        if start is None:
            start = r
        if k + 1 == len(ranks) or ranks[k + 1] != r + 1:
            runs.append(f"{start}" if start == r else f"{start}-{r}")
            start = None
    return ", ".join(runs)
