"""The reward-learning experiment of §8 on the built-in village.

Trains three models on the village's demonstrations (training area, no mud):

- ``rabrl-uniform``: RABRL, exact posterior with the modified uniform prior (3.10), risk-averse
  weights (§5);
- ``rabrl-dirichlet``: RABRL with a Dirichlet prior (3.11)-(3.12) preferring asphalt;
- ``maxent``: the maximum-entropy IRL baseline (§6), projected onto the range of ``W``,

with ``beta = 0.3``, ``epsilon = 0.01``, ``W = {-2, -1, 0, 1}`` and one shared step cost
(:func:`rabrl_jax.default_step_cost`). Each model's weights become a costmap (§7,
``cost = max(W) - R_w + 1``) on each run's noisy map; every (scenario, model, run) is planned
and judged on the true map: risk (3.15) on mud and path length in metres, with two-sided Welch
tests between models.

Writes into the output folder: ``results.md`` (all tables), ``entropy.csv``, ``weights.csv``,
``risk.csv``, ``length.csv``, ``pvalues.csv``, ``runs.csv``, and the figures
``marginals.png``, ``costmaps.png`` and ``risk_vs_length.png``.

Run: ``rabrl demo --out results/village``. The figures are drawn by
:mod:`rabrl_jax.experiments.village_figures`.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import numpy as np

BETA = 0.3
EPSILON = 0.01
VALUES = (-2.0, -1.0, 0.0, 1.0)
DIRICHLET_ALPHA = (1.5, 4.0, 1.5)  # grass, asphalt, mud: prefers asphalt
NUM_RUNS = 5
MODELS = ("rabrl-uniform", "rabrl-dirichlet", "maxent")
COMPARISONS = (("rabrl-dirichlet", "maxent"), ("rabrl-uniform", "maxent"))
SENSITIVITY_ALPHAS = ((1.1, 1.5, 1.1), (1.5, 2.0, 1.5), DIRICHLET_ALPHA, (2.0, 8.0, 2.0))
SENSITIVITY_HEADER = [
    "alpha (grass, asphalt, mud)",
    "H(mud)",
    "w_mud",
    "mean risk",
    "mean length (m)",
]


def fit_models(vil, *, beta=BETA, epsilon=EPSILON, values=VALUES, alpha=DIRICHLET_ALPHA):
    """Fit the three models on the village's training area.

    Returns:
      ``dict`` model -> ``{"weights": [D], "marginals": [D, K] or None, "entropy": [D] or
      None}``, plus ``"step_cost"``.
    """
    import rabrl_jax as rj
    from rabrl_jax.engine.baseline import maxent_irl

    mdp = vil.training_mdp()
    demos = list(vil.scenario.demos)
    space = rj.RewardSpace(values, mdp.num_features)
    c = rj.default_step_cost(mdp, space, beta)
    out = {"step_cost": c}
    for name, prior in (
        ("rabrl-uniform", rj.priors.modified_uniform()),
        ("rabrl-dirichlet", rj.priors.dirichlet(alpha)),
    ):
        post = rj.discrete_posterior(mdp, demos, space, beta=beta, prior=prior, step_cost=c)
        out[name] = {
            "weights": np.asarray(rj.risk_averse_weights(post, epsilon), np.float64),
            "marginals": post.marginals(),
            "entropy": post.entropy(),
        }
    w = maxent_irl(mdp, demos, beta=beta, step_cost=c, bounds=(min(values), max(values)))
    out["maxent"] = {"weights": w, "marginals": None, "entropy": None}
    return out


def evaluate(vil, weights, *, num_runs=NUM_RUNS, seed=0, values=VALUES, progress=True):
    """Plan every (scenario, model, run) on noisy maps; judge risk and length on the true map.

    Args:
      weights: ``dict`` model name -> ``[D]`` weight vector.

    The same noisy map is used for every model within a (scenario, run), so the comparison is
    paired in the map noise.

    Returns:
      A list of run records (dicts) and the per-(scenario, model) paths.
    """
    from tqdm.auto import tqdm

    from rabrl_jax.nav.costmap import costmap
    from rabrl_jax.nav.metrics import path_length, risk
    from rabrl_jax.nav.planning import plan
    from rabrl_jax.scenarios.village import noisy_mdp

    scen = vil.scenario
    true = scen.mdp
    danger = scen.dangerous_index
    ss = np.random.SeedSequence([seed, 8])
    rngs = [np.random.default_rng(s) for s in ss.spawn(len(scen.tests) * num_runs)]
    runs, paths = [], {}
    total = len(scen.tests) * num_runs * len(weights)
    bar = tqdm(total=total, desc="planning", unit="run", disable=not progress)
    try:
        for ti, test in enumerate(scen.tests):
            for k in range(num_runs):
                noisy = noisy_mdp(vil, rngs[ti * num_runs + k])
                for model, w in weights.items():
                    cost = costmap(noisy, w, c_min=1.0, reference=max(values))
                    cells = plan(cost, test.start, test.goal)
                    runs.append(
                        {
                            "scenario": test.name,
                            "model": model,
                            "run": k,
                            "risk": risk(cells, true.features_np, danger),
                            "length_m": path_length(cells, true.resolution),
                        }
                    )
                    paths.setdefault((test.name, model), []).append(cells)
                    bar.update(1)
    finally:
        bar.close()
    return runs, paths


def dirichlet_sensitivity(vil, *, num_runs=NUM_RUNS, seed=0, alphas=SENSITIVITY_ALPHAS):
    """Refit RABRL-Dirichlet for each ``alpha`` and plan all scenarios and runs.

    Returns:
      Table rows: alpha, mud's entropy, mud's risk-averse weight, the mean risk and mean path
      length over all (scenario, run).
    """
    import rabrl_jax as rj

    mdp = vil.training_mdp()
    demos = list(vil.scenario.demos)
    space = rj.RewardSpace(VALUES, mdp.num_features)
    c = rj.default_step_cost(mdp, space, BETA)
    mud = vil.scenario.dangerous_index
    rows = []
    for alpha in alphas:
        post = rj.discrete_posterior(
            mdp, demos, space, beta=BETA, prior=rj.priors.dirichlet(alpha), step_cost=c
        )
        w = np.asarray(rj.risk_averse_weights(post, EPSILON), np.float64)
        runs, _ = evaluate(vil, {"d": w}, num_runs=num_runs, seed=seed, progress=False)
        rows.append(
            [
                ", ".join(f"{a:g}" for a in alpha),
                _fmt(float(post.entropy()[mud])),
                _fmt(float(w[mud])),
                _fmt(float(np.mean([r["risk"] for r in runs]))),
                _fmt(float(np.mean([r["length_m"] for r in runs])), 2),
            ]
        )
    return rows


def claim_check(summary, fits) -> list[str]:
    """The experiment's claim (§8), one line per part, computed from the results."""
    terr = summary["terrains"]
    mud = terr.index("mud") if "mud" in terr else len(terr) - 1
    tests = sorted({t for t, _ in summary["mean_risk"]})
    lines = []
    for m in MODELS[:2]:
        ent, w = fits[m]["entropy"], fits[m]["weights"]
        lines.append(
            f"{m}: mud has the highest entropy: {'yes' if np.argmax(ent) == mud else 'no'}; "
            f"mud has the lowest weight: {'yes' if w[mud] <= w.min() else 'no'} "
            f"(w_mud = {w[mud]:.3f}, H = {ent[mud]:.3f}, threshold 1 - epsilon = {1 - EPSILON:g})"
        )
        below = [t for t in tests if summary["mean_risk"][t, m] < summary["mean_risk"][t, "maxent"]]
        zero = [t for t in tests if summary["mean_risk"][t, m] == 0.0]
        ratio = [summary["mean_length"][t, m] / summary["mean_length"][t, "maxent"] for t in tests]
        lines.append(
            f"{m}: mean risk below the baseline's in {len(below)}/{len(tests)} scenarios, zero in "
            f"{len(zero)}/{len(tests)}; path length / baseline's: "
            + ", ".join(f"{t} {r:.2f}x" for t, r in zip(tests, ratio, strict=True))
        )
    wb = fits["maxent"]["weights"]
    g = terr.index("grass") if "grass" in terr else 0
    a = terr.index("asphalt") if "asphalt" in terr else 1
    ref = max(VALUES)
    ratios = {
        m: (ref - fits[m]["weights"][mud] + 1.0) / (ref - fits[m]["weights"][a] + 1.0)
        for m in MODELS
    }
    lines.append(
        "costmap cost ratio mud : asphalt (a model prefers crossing a mud band to a mud-free road "
        "detour when the detour is longer than about this factor): "
        + ", ".join(f"{m} {r:.2f}" for m, r in ratios.items())
    )
    lines.append(
        f"maxent: w_mud = {wb[mud]:.3f}, w_grass = {wb[g]:.3f}: mud ranked above grass: "
        f"{'yes' if wb[mud] > wb[g] else 'no'}"
    )
    return lines


def _fmt(v, nd=3):
    if v is None or (isinstance(v, float) and np.isnan(v)):
        return "n/a"
    return f"{v:.{nd}f}"


def _table(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(x) for x in r) + " |" for r in rows]
    return "\n".join(lines)


def _write_csv(path: Path, header, rows):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)


def summarise(vil, fits, runs):
    """Tables (as row lists) from the fits and run records."""
    from rabrl_jax.nav.metrics import welch_test

    terrains = list(vil.scenario.terrains)
    tests = [t.name for t in vil.scenario.tests]
    ent = [[m] + [_fmt(float(x)) for x in fits[m]["entropy"]] for m in MODELS[:2]]
    ent.append(["maxent"] + ["n/a"] * len(terrains))
    wts = [[m] + [_fmt(float(x)) for x in fits[m]["weights"]] for m in MODELS]

    def sample(t, m, key):
        return np.array([r[key] for r in runs if r["scenario"] == t and r["model"] == m])

    risk_rows, len_rows, p_rows = [], [], []
    mean_risk, mean_len, pvals = {}, {}, {}
    for t in tests:
        rr, lr = [t], [t]
        for m in MODELS:
            a, b = sample(t, m, "risk"), sample(t, m, "length_m")
            mean_risk[t, m], mean_len[t, m] = float(a.mean()), float(b.mean())
            rr.append(f"{a.mean():.3f} ± {a.std(ddof=1) if a.size > 1 else 0.0:.3f}")
            lr.append(f"{b.mean():.2f} ± {b.std(ddof=1) if b.size > 1 else 0.0:.2f}")
        risk_rows.append(rr)
        len_rows.append(lr)
        for m1, m2 in COMPARISONS:
            if sample(t, m1, "risk").size < 2:
                pr = pl = float("nan")
            else:
                pr = welch_test(sample(t, m1, "risk"), sample(t, m2, "risk")).pvalue
                pl = welch_test(sample(t, m1, "length_m"), sample(t, m2, "length_m")).pvalue
            pvals[t, m1, m2] = (pr, pl)
            p_rows.append([t, f"{m1} vs {m2}", _fmt(pr, 4), _fmt(pl, 4)])
    return {
        "terrains": terrains,
        "entropy_rows": ent,
        "weight_rows": wts,
        "risk_rows": risk_rows,
        "length_rows": len_rows,
        "p_rows": p_rows,
        "mean_risk": mean_risk,
        "mean_length": mean_len,
        "pvalues": pvals,
    }


def markdown(summary, *, step_cost, seconds, num_runs, small) -> str:
    terr = summary["terrains"]
    parts = [
        f"# Village experiment ({'small' if small else 'full'} village, {num_runs} noisy-map "
        f"runs per scenario)",
        "",
        f"beta = {BETA}, epsilon = {EPSILON}, W = {list(VALUES)}, step cost c = {step_cost:.3f}, "
        f"Dirichlet alpha = {list(DIRICHLET_ALPHA)} ({', '.join(terr)}). Runtime {seconds:.1f} s.",
        "",
        "## Marginal entropies (3.14)",
        "",
        _table(["model"] + terr, summary["entropy_rows"]),
        "",
        "## Weight vectors (risk-averse for RABRL)",
        "",
        _table(["model"] + terr, summary["weight_rows"]),
        "",
        "## Mean risk (fraction of path states on mud, true map; mean ± sd over runs)",
        "",
        _table(["scenario"] + list(MODELS), summary["risk_rows"]),
        "",
        "## Mean path length (m)",
        "",
        _table(["scenario"] + list(MODELS), summary["length_rows"]),
        "",
        "## Welch two-sided p-values",
        "",
        _table(["scenario", "comparison", "p (risk)", "p (length)"], summary["p_rows"]),
        "",
    ]
    if summary.get("sensitivity_rows"):
        parts += [
            "## Dirichlet prior: sensitivity to alpha (mean over all scenarios and runs)",
            "",
            _table(SENSITIVITY_HEADER, summary["sensitivity_rows"]),
            "",
        ]
    if summary.get("claim"):
        parts += ["## Claim check (§8)", ""] + [f"- {x}" for x in summary["claim"]] + [""]
    return "\n".join(parts)


def run(
    out_dir, small: bool = False, seed: int = 0, progress: bool = True, sensitivity: bool = True
) -> dict:
    """Run the village experiment and write its tables and figures into ``out_dir``.

    Args:
      out_dir: output folder (created).
      small: the reduced village with 1 run per scenario (for tests).
      seed: seed of the village generator and of the map noise.
      progress: progress notes on stderr and a progress bar over the planning runs.
      sensitivity: also refit the Dirichlet model for the alphas of
        :data:`SENSITIVITY_ALPHAS` and report mud's entropy, weight and the mean risk.

    Returns:
      A dict with ``fits`` (per model: weights, marginals, entropy), ``runs`` (one record per
      (scenario, model, run)), ``summary`` (tables and ``mean_risk`` / ``mean_length`` /
      ``pvalues`` keyed by scenario and model), ``markdown`` and ``seconds``.
    """
    from rabrl_jax.scenarios import village

    t0 = time.perf_counter()

    def say(text: str) -> None:  # a progress note on stderr, with the time so far
        if progress:
            print(
                f"village: {text} ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True
            )

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    say("generating the village")
    vil = village.generate(seed, small=small)
    num_runs = 1 if small else NUM_RUNS
    say(f"fitting {', '.join(MODELS)} on the training area")
    fits = fit_models(vil)
    weights = {m: fits[m]["weights"] for m in MODELS}
    say(f"planning {num_runs} noisy-map run(s) per scenario and model")
    runs, paths = evaluate(vil, weights, num_runs=num_runs, seed=seed, progress=progress)
    summary = summarise(vil, fits, runs)
    if sensitivity:
        say(f"Dirichlet sensitivity: refitting for alpha in {list(SENSITIVITY_ALPHAS)}")
    sens = dirichlet_sensitivity(vil, num_runs=num_runs, seed=seed) if sensitivity else []
    summary["sensitivity_rows"] = sens
    summary["claim"] = claim_check(summary, fits)
    terr = summary["terrains"]
    _write_csv(out / "entropy.csv", ["model"] + terr, summary["entropy_rows"])
    _write_csv(out / "weights.csv", ["model"] + terr, summary["weight_rows"])
    _write_csv(
        out / "risk.csv",
        ["scenario", "model", "mean_risk"],
        [[t, m, f"{v:.6f}"] for (t, m), v in summary["mean_risk"].items()],
    )
    _write_csv(
        out / "length.csv",
        ["scenario", "model", "mean_length_m"],
        [[t, m, f"{v:.4f}"] for (t, m), v in summary["mean_length"].items()],
    )
    _write_csv(
        out / "pvalues.csv",
        ["scenario", "model_a", "model_b", "p_risk", "p_length"],
        [[t, a, b, pr, pl] for (t, a, b), (pr, pl) in summary["pvalues"].items()],
    )
    _write_csv(
        out / "runs.csv",
        ["scenario", "model", "run", "risk", "length_m"],
        [[r["scenario"], r["model"], r["run"], r["risk"], r["length_m"]] for r in runs],
    )
    if sens:
        _write_csv(out / "dirichlet_sensitivity.csv", SENSITIVITY_HEADER, sens)
    from rabrl_jax.experiments.village_figures import figures

    say("drawing the figures")
    figures(out, vil, fits, paths, runs, models=MODELS, values=VALUES)
    seconds = time.perf_counter() - t0
    md = markdown(
        summary, step_cost=fits["step_cost"], seconds=seconds, num_runs=num_runs, small=small
    )
    (out / "results.md").write_text(md)
    return {
        "fits": fits,
        "runs": runs,
        "summary": summary,
        "markdown": md,
        "seconds": seconds,
        "out_dir": out,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="The village reward-learning experiment (§8).")
    p.add_argument("--out", default="results/village", help="output folder")
    p.add_argument("--small", action="store_true", help="the reduced village, 1 run")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    res = run(a.out, small=a.small, seed=a.seed, progress=not a.no_progress)
    print(res["markdown"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
