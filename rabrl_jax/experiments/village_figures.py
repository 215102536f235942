"""Figures of the village experiment (§8): posterior marginals, costmaps with planned
paths, and risk against path length. Each figure says what it shows: titles, axis units, colour
bars and legends."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["figures"]


def figures(out: Path, vil, fits, paths, runs, *, models, values):
    """Write ``marginals.png``, ``costmaps.png`` and ``risk_vs_length.png`` into ``out``.

    Args:
      out: the output folder.
      vil: the :class:`rabrl_jax.scenarios.village.Village`.
      fits: ``{model: {"weights", "marginals", "entropy", ...}}``.
      paths: ``{(test name, model): [paths [T, 2]]}`` planned on the noisy maps.
      runs: one dict per (scenario, model, run) with ``length_m`` and ``risk``.
      models: the model names, in order (the first two are RABRL models with marginals).
      values: the value set ``W``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for draw, name in (
        (_marginals_figure, "marginals.png"),
        (_costmaps_figure, "costmaps.png"),
        (_risk_length_figure, "risk_vs_length.png"),
    ):
        fig = draw(plt, vil, fits, paths, runs, models, values)
        fig.savefig(out / name, dpi=110)
        plt.close(fig)


def _marginals_figure(plt, vil, fits, paths, runs, models, values):
    terr = list(vil.scenario.terrains)
    fig, axes = plt.subplots(1, len(terr), figsize=(3.4 * len(terr), 3.2), sharey=True)
    x = np.arange(len(values))
    for i, ax in enumerate(np.atleast_1d(axes)):
        for k, m in enumerate(models[:2]):
            ax.bar(x + (k - 0.5) * 0.38, fits[m]["marginals"][i], 0.38, label=m)
        ax.set_xticks(x, [f"{v:g}" for v in values])
        ent = ", ".join(f"{fits[m]['entropy'][i]:.2f}" for m in models[:2])
        ax.set_title(f"{terr[i]}\nnormalised entropy {ent}", fontsize=9)
        ax.set_xlabel("weight value w")
    np.atleast_1d(axes)[0].set_ylabel("posterior marginal P(w)")
    np.atleast_1d(axes)[0].legend(fontsize=7)
    fig.suptitle("posterior marginals of each terrain's weight (RABRL)", fontsize=10)
    fig.tight_layout()
    return fig


def _costmaps_figure(plt, vil, fits, paths, runs, models, values):
    """Rows: models; columns: test scenarios. Each panel: the model's costmap on the true map
    (a colour bar in cost units), obstacles dark grey, the true mud outlined, and the paths
    planned on each noisy-map run; axes in metres."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    from rabrl_jax.nav.costmap import costmap

    tests = vil.scenario.tests
    fig, axes = plt.subplots(
        len(models),
        len(tests),
        figsize=(3.0 * len(tests) + 1.6, 3.0 * len(models) + 0.9),
        squeeze=False,
    )
    true = vil.scenario.mdp
    H, W = true.shape
    res = float(true.resolution)
    ox, oy = (float(v) for v in true.origin)
    extent = (ox, ox + W * res, oy, oy + H * res)
    cmap = plt.get_cmap("viridis").with_extremes(bad="0.3")  # obstacles: dark grey
    mud = true.features_np[..., vil.scenario.dangerous_index] > 0.5
    cx = ox + (np.arange(W) + 0.5) * res
    cy = oy + (np.arange(H) + 0.5) * res
    im = None
    for i, m in enumerate(models):
        cost = costmap(true, fits[m]["weights"], c_min=1.0, reference=max(values))
        shown = np.where(np.isfinite(cost), cost, np.nan)
        for j, t in enumerate(tests):
            ax = axes[i, j]
            im = ax.imshow(
                shown,
                origin="lower",
                cmap=cmap,
                vmin=1,
                vmax=4,
                extent=extent,
                interpolation="nearest",
            )
            ax.contour(cx, cy, mud, levels=[0.5], colors="saddlebrown", linewidths=1.2)
            for p in paths[t.name, m]:
                ax.plot(cx[p[:, 1]], cy[p[:, 0]], "-", color="red", lw=1.0, alpha=0.7)
            ax.plot(cx[t.start[1]], cy[t.start[0]], "o", mfc="white", mec="black", ms=6)
            ax.plot(cx[t.goal[1]], cy[t.goal[0]], "^", mfc="white", mec="black", ms=7)
            r0 = max(min(t.start[0], t.goal[0]) - 18, 0)
            r1 = min(max(t.start[0], t.goal[0]) + 18, H)
            c0 = max(min(t.start[1], t.goal[1]) - 6, 0)
            c1 = min(max(t.start[1], t.goal[1]) + 6, W)
            ax.set_xlim(ox + c0 * res, ox + c1 * res)
            ax.set_ylim(oy + r0 * res, oy + r1 * res)
            ax.tick_params(labelsize=7)
            if i == len(models) - 1:
                ax.set_xlabel("x (m)", fontsize=8)
            if i == 0:
                ax.set_title(f"test scenario {t.name}", fontsize=10)
            if j == 0:
                ax.set_ylabel(f"{m}\ny (m)", fontsize=9)
    worst = 1 + max(values) - min(values)
    fig.subplots_adjust(left=0.09, right=0.86, bottom=0.1, top=0.92, wspace=0.25, hspace=0.22)
    cax = fig.add_axes((0.89, 0.3, 0.018, 0.45))
    fig.colorbar(im, cax=cax)
    cax.set_ylabel(f"traversal cost max(W) - w . phi + 1\n(1 best, {worst:g} worst)", fontsize=8)
    handles = [
        Patch(facecolor="0.3", label="obstacle (not passable)"),
        Line2D([], [], color="saddlebrown", lw=1.2, label="true mud (the dangerous terrain)"),
        Line2D([], [], color="red", lw=1.0, label="planned path, one per noisy-map run"),
        Line2D([], [], ls="", marker="o", mfc="white", mec="black", label="start"),
        Line2D([], [], ls="", marker="^", mfc="white", mec="black", label="goal"),
    ]
    fig.legend(handles=handles, loc="lower center", ncol=5, fontsize=8, frameon=False)
    fig.suptitle(
        "each model's costmap on the true village, and its paths planned on noisy maps",
        fontsize=11,
    )
    return fig


def _risk_length_figure(plt, vil, fits, paths, runs, models, values):
    tests = vil.scenario.tests
    fig, ax = plt.subplots(figsize=(6, 5.0))
    markers = {t.name: mk for t, mk in zip(tests, "os^Dv", strict=False)}
    # one marker per (model, scenario) and distinct outcome, its area the number of runs
    counts: dict = {}
    for k, m in enumerate(models):
        for t in tests:
            for r in runs:
                if r["model"] == m and r["scenario"] == t.name:
                    key = (k, t.name, round(r["length_m"], 2), round(r["risk"], 3))
                    counts[key] = counts.get(key, 0) + 1
    lengths = [key[2] for key in counts] or [0.0]
    step = 0.03 * max(max(lengths) - min(lengths), 1.0)
    # markers of different models or scenarios at the same point are set `step` apart
    # sideways, centred on it, so that none hides another
    at_point: dict = {}
    for key in counts:
        at_point.setdefault(key[2:], []).append(key)
    offset = {
        key: (j - (len(same) - 1) / 2) * step
        for same in at_point.values()
        for j, key in enumerate(same)
    }
    for k, m in enumerate(models):
        for t in tests:
            keys = [key for key in counts if key[:2] == (k, t.name)]
            if keys:
                ax.scatter(
                    [key[2] + offset[key] for key in keys],
                    [key[3] for key in keys],
                    s=[24 * counts[key] for key in keys],
                    facecolors="none",
                    edgecolors=f"C{k}",
                    marker=markers[t.name],
                    linewidths=1.2,
                    label=f"{m} {t.name}",
                )
    ax.set_xlabel("path length (m)")
    ax.set_ylabel("risk (fraction of the path on mud)")
    most = max(counts.values(), default=1)
    spread = any(len(same) > 1 for same in at_point.values())
    note = f"; markers at one point set {step:.2f} m apart" if spread else ""
    ax.set_title(
        "risk vs path length of each model's planned paths\n"
        f"marker area: runs with that outcome (1 to {most}){note}",
        fontsize=9,
    )
    # below the axes: inside, it sat on the markers of the longest or riskiest runs
    legend = ax.legend(
        fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.14), frameon=False
    )
    for handle in legend.legend_handles:
        handle.set_sizes([40])
    fig.tight_layout()
    return fig
