"""Risk layers on the built-in village (§11.1): what a costmap planner gets from them.

The exact posterior of the village's training demonstrations (modified uniform prior,
``beta = 0.3``, ``W = {-2, -1, 0, 1}``, as in :mod:`.village`) gives, on the village map, the
three layers ``rabrl fit`` writes: the entropy rule's costmap (§5, §7), the CVaR layer
(:func:`rabrl_jax.cvar_costmap`) and the uncertainty layer
(:func:`rabrl_jax.uncertainty_costmap`). For each test scenario three paths are compared:

- ``costmap (entropy rule)``: Dijkstra (:func:`rabrl_jax.plan`, NavFn-like: a move costs its
  length times the mean of its end cells' costs) on the entropy rule's costmap;
- ``Dijkstra on CVaR layer``: the same Dijkstra on the CVaR layer, what any nav2 planner
  would do with the ``costmap_cvar`` file;
- ``cvar_plan``: :func:`rabrl_jax.cvar_plan`, the path of least ``CVaR_alpha`` of the whole
  path's cost (a linear program over the posterior's support).

Each is judged by its risk (3.15, the fraction of its cells on mud), its length in metres,
and the exact ``E[C]`` and ``CVaR_alpha[C]`` of its cost ``C`` under the posterior (the cost
of §11.1, moves priced by the cell entered), with the layer's bound ``sum_e l_e cvar(s_e)``
beside it.

Writes ``risk_layers.md``, ``risk_layers.csv`` and ``risk_layers.png`` into the output folder.
Run: ``python -m rabrl_jax.experiments.risk_layers_report --out results/risk_layers``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
from scipy.special import logsumexp

__all__ = ["HEADER", "compare", "layers_figure", "main", "markdown", "run", "village_panels"]

ALPHA = 0.1
PLANNERS = ("costmap (entropy rule)", "Dijkstra on CVaR layer", "cvar_plan")
POSTERIORS = ("training demos", "third demo alone", "prior only")
HEADER = [
    "posterior",
    "scenario",
    "planner",
    "risk (mud)",
    "length (m)",
    "E[C]",
    "CVaR[C]",
    "sum of cell CVaRs",
    "seconds",
]


def _posteriors(vil) -> dict:
    """``{name: (posterior, entropy rule weights)}`` (:data:`POSTERIORS`): the exact posterior
    of the training demonstrations, of their third alone (grass less certain, mud unseen),
    and the prior alone (no demonstration: every terrain uncertain)."""
    import rabrl_jax as rj
    from rabrl_jax.experiments import village as vexp

    mdp = vil.training_mdp()
    space = rj.RewardSpace(vexp.VALUES, mdp.num_features)
    c = rj.default_step_cost(mdp, space, vexp.BETA)
    prior = rj.priors.modified_uniform()
    demos = list(vil.scenario.demos)
    post = rj.discrete_posterior(mdp, demos, space, beta=vexp.BETA, prior=prior, step_cost=c)
    # one demonstration's posterior from its own log-likelihood column: no second solve
    ll = post.demo_log_likelihood[:, min(2, len(demos) - 1)]
    lp = post.log_prior + ll
    one = dataclasses.replace(
        post,
        log_prob=lp - logsumexp(lp),
        log_likelihood=ll,
        demo_log_likelihood=ll[:, None],
    )
    posts = (post, one, rj.Posterior.from_prior(space, beta=vexp.BETA, step_cost=c, prior=prior))
    return {
        name: (p, np.asarray(rj.risk_averse_weights(p, vexp.EPSILON), np.float64))
        for name, p in zip(POSTERIORS, posts, strict=True)
    }


def _layers(mdp, post, weights, alphas):
    """``(costmap, {alpha: CVaR layer}, uncertainty layer)``, each ``[H, W]``, of the
    village, as ``rabrl fit`` writes them."""
    import rabrl_jax as rj
    from rabrl_jax.experiments import village as vexp

    unknown = rj.unobserved(mdp)
    cost = rj.costmap(
        mdp,
        weights,
        reference=max(vexp.VALUES),
        unknown=unknown,
        unknown_reward=min(vexp.VALUES),
    )
    cv = {a: rj.cvar_costmap(mdp, post, alpha=a, unknown=unknown).cost for a in alphas}
    un = rj.uncertainty_costmap(mdp, post, unknown=unknown).cost
    return cost, cv, un


def _record(mdp, post, planner, cells, layer, alpha, danger, seconds):
    """One row: the path judged under the posterior and on mud."""
    from rabrl_jax.nav.costmap import unobserved
    from rabrl_jax.nav.metrics import path_length, risk
    from rabrl_jax.nav.path_risk import cvar, path_costs

    sup = post.support()
    c = path_costs(mdp, sup.weights, cells, unknown=unobserved(mdp))
    steps = np.hypot(*np.diff(cells, axis=0).T)
    return {
        "planner": planner,
        "risk": risk(cells, mdp.features_np, danger),
        "length_m": path_length(cells, mdp.resolution),
        "mean_cost": float(sup.prob @ c),
        "cvar": cvar(c, sup.prob, alpha),
        "cell_cvar_sum": float(np.sum(steps * layer[cells[1:, 0], cells[1:, 1]])),
        "seconds": seconds,
        "alpha": alpha,
    }


def compare(vil, post, weights, *, alpha=ALPHA):
    """The three planners on every test scenario of the village, under one posterior.

    Returns:
      ``(records, paths)``: one dict per (scenario, planner) (the columns of
      :data:`HEADER`), ``{(scenario, planner): cells [T, 2]}``.
    """
    from rabrl_jax.nav.cvar_planner import cvar_plan
    from rabrl_jax.nav.planning import plan

    mdp = vil.scenario.mdp
    danger = vil.scenario.dangerous_index
    t0 = time.perf_counter()
    cost, cvs, _ = _layers(mdp, post, weights, (alpha,))
    cv = cvs[alpha]
    t_layer = time.perf_counter() - t0
    records, paths = [], {}
    for test in vil.scenario.tests:
        for planner in PLANNERS:
            t0 = time.perf_counter()
            if planner == "cvar_plan":
                cells = cvar_plan(mdp, post, test.start, test.goal, alpha=alpha).path
            else:
                cells = plan(cost if planner.startswith("costmap") else cv, test.start, test.goal)
            sec = time.perf_counter() - t0 + (t_layer if planner.startswith("Dijkstra") else 0)
            cells = np.asarray(cells, np.int64)
            rec = _record(mdp, post, planner, cells, cv, alpha, danger, sec)
            records.append({"scenario": test.name, **rec})
            paths[(test.name, planner)] = cells
    return records, paths


def layers_figure(path, mdp, panels, *, paths=None, title=None) -> None:
    """Layers side by side, obstacles dark grey, axes in metres.

    Args:
      path: the PNG to write.
      mdp: the map (shape, resolution, origin).
      panels: ``[(layer [H, W], title, colour-bar label, kind)]``, ``kind`` ``"cost"`` (all
        cost panels share one colour scale) or ``"entropy"`` (``[0, 1]``).
      paths: optional ``{label: cells [T, 2]}`` drawn on every panel.
      title: the figure's title.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    H, W = mdp.shape
    res = float(mdp.resolution)
    ox, oy = (float(v) for v in mdp.origin)
    extent = (ox, ox + W * res, oy, oy + H * res)
    costs = [layer[np.isfinite(layer)] for layer, _, _, kind in panels if kind == "cost"]
    lo = float(min(c.min() for c in costs)) if costs else 0.0
    hi = float(max(c.max() for c in costs)) if costs else 1.0
    n = len(panels)
    fig, axes = plt.subplots(1, n, figsize=(4.6 * n, 4.6 * H / W + 1.7), squeeze=False)
    for ax, (layer, name, unit, kind) in zip(axes[0], panels, strict=True):
        cmap = plt.get_cmap("viridis" if kind == "cost" else "magma").with_extremes(bad="0.3")
        data = np.ma.masked_invalid(np.where(np.isfinite(layer), layer, np.nan))
        lim = (lo, hi) if kind == "cost" else (0.0, 1.0)
        im = ax.imshow(data, origin="lower", extent=extent, cmap=cmap, vmin=lim[0], vmax=lim[1])
        cb = fig.colorbar(im, ax=ax, orientation="horizontal", fraction=0.06, pad=0.16)
        cb.set_label(unit, fontsize=8)
        cb.ax.tick_params(labelsize=7)
        for k, (label, cells) in enumerate((paths or {}).items()):
            xy = np.asarray(cells, np.float64)
            ax.plot(ox + (xy[:, 1] + 0.5) * res, oy + (xy[:, 0] + 0.5) * res, lw=2.0,
                    color=("tab:red", "black", "tab:cyan")[k % 3], ls=("-", "--", ":")[k % 3],
                    label=label)  # fmt: skip
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("x (m)", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0][0].set_ylabel("y (m)", fontsize=8)
    fig.suptitle(title or "risk layers of the posterior (dark grey: obstacles)", fontsize=10)
    fig.tight_layout(rect=(0, 0.06 if paths else 0, 1, 1))
    if paths:
        handles, labels = axes[0][0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def village_panels(mdp, post, weights, alpha) -> list:
    """The figure's panels: the entropy rule's costmap, the CVaR layer at ``alpha`` (and at
    0.5 when ``alpha < 0.5``: how the level changes it), the uncertainty layer."""
    alphas = (alpha, 0.5) if alpha < 0.5 else (alpha,)
    cost, cvs, un = _layers(mdp, post, weights, alphas)
    panels = [(cost, "costmap (entropy rule's weights, as rabrl fit)", "traversal cost", "cost")]
    for a in alphas:
        panels.append((cvs[a], f"CVaR layer, alpha = {a:g}: CVaR of each cell's cost", "cost",
                       "cost"))  # fmt: skip
    panels.append(
        (un, "uncertainty layer: entropy of each cell's cost", "0 sure .. 1 maximal", "entropy")
    )
    return panels


def _fmt(r, key, nd=2):
    return f"{r[key]:.{nd}f}"


def rows(records):
    """Markdown table rows, in :data:`HEADER` order."""
    return [
        [
            r["posterior"],
            r["scenario"],
            r["planner"],
            _fmt(r, "risk", 3),
            _fmt(r, "length_m"),
            _fmt(r, "mean_cost"),
            _fmt(r, "cvar"),
            _fmt(r, "cell_cvar_sum"),
            _fmt(r, "seconds"),
        ]  # fmt: skip
        for r in records
    ]


def run(out_dir, *, small: bool = False, progress: bool = False, seed: int = 0, alpha=ALPHA):
    """The comparison on the village: table, CSV and the layers figure.

    Args:
      out_dir: output folder (created).
      small: the reduced village (seconds).
      progress: progress notes on stderr.
      seed: the village generator's seed.
      alpha: the CVaR level of the layer and of :func:`rabrl_jax.cvar_plan`.

    Returns:
      ``{"markdown", "records", "out_dir", "seconds"}``.
    """
    from rabrl_jax.nav.path_risk import check_alpha
    from rabrl_jax.scenarios import village

    a = check_alpha(alpha)
    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)

    def say(text):
        if progress:
            print(f"[{time.perf_counter() - t0:6.1f} s] risk layers: {text}", file=sys.stderr)

    vil = village.generate(seed, small=small)
    say("exact posterior of the training demonstrations ...")
    posts = _posteriors(vil)
    records, all_paths = [], {}
    for name, (post, weights) in posts.items():
        say(f"layers and plans ({name}) ...")
        recs, paths = compare(vil, post, weights, alpha=a)
        records += [{"posterior": name, **r} for r in recs]
        all_paths[name] = paths
    with open(out / "risk_layers.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(records[0]))
        w.writeheader()
        w.writerows(records)
    name = POSTERIORS[1]
    post, weights = posts[name]
    test = _most_different(vil.scenario.tests, all_paths[name])
    layers_figure(
        out / "risk_layers.png",
        vil.scenario.mdp,
        village_panels(vil.scenario.mdp, post, weights, a),
        paths={p: all_paths[name][(test.name, p)] for p in PLANNERS},
        title=f"{vil.scenario.name}, posterior of the {name}: its layers, and the paths of "
        f"{test.name} (dark grey: obstacles)",
    )
    secs = time.perf_counter() - t0
    md = markdown(records, a, small, secs)
    (out / "risk_layers.md").write_text(md + "\n")
    return {"markdown": md, "records": records, "out_dir": str(out), "seconds": secs}


def _most_different(tests, paths):
    """The test whose costmap path and cvar_plan path differ the most in length (the first
    on ties)."""
    from rabrl_jax.nav.metrics import path_length

    def gap(t):
        return abs(
            path_length(paths[(t.name, PLANNERS[0])], 1.0)
            - path_length(paths[(t.name, PLANNERS[2])], 1.0)
        )

    return max(tests, key=gap)


def markdown(records, alpha, small, seconds) -> str:
    """The report: what the table shows, the table, the files."""
    table = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    table += ["| " + " | ".join(r) + " |" for r in rows(records)]
    return "\n".join(
        [
            f"# Risk layers on the {'small ' if small else ''}village (alpha = {alpha:g})",
            "",
            "Paths by Dijkstra (rabrl_jax.plan, NavFn-like) on the entropy rule's costmap and "
            "on the CVaR layer (what a nav2 planner does with costmap_cvar), and cvar_plan's "
            "path, under three posteriors: the training demonstrations' (only mud uncertain), "
            "the third demonstration's alone (grass less certain too) and the prior alone "
            "(every terrain uncertain). Each path is judged by its risk on mud, "
            "its length, and the exact E[C] and CVaR[C] of its cost under that posterior; "
            "'sum of cell CVaRs' is the CVaR layer's bound on CVaR[C] along the path (never "
            "below it: subadditivity). 'seconds' includes building the CVaR layer for the "
            "Dijkstra on it.",
            "",
            *table,
            "",
            f"{seconds:.1f} s. Files: risk_layers.csv, risk_layers.png.",
        ]
    )


def main(argv=None) -> int:
    """``python -m rabrl_jax.experiments.risk_layers_report [--out DIR] [--small]``."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="results/risk_layers", help="output folder (%(default)s)")
    p.add_argument("--small", action="store_true", help="the reduced village")
    p.add_argument("--alpha", type=float, default=ALPHA, help="CVaR level in (0, 1] (%(default)s)")
    a = p.parse_args(argv)
    res = run(a.out, small=a.small, progress=True, alpha=a.alpha)
    print(res["markdown"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
