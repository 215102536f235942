"""Beyond the entropy rule (§11): CVaR planning and active demonstration queries on the
built-in village of §8.

(a) Risk vs path length. The exact posterior of the village's training demonstrations (modified
    uniform prior, ``beta = 0.3``, ``W = {-2, -1, 0, 1}``, as in :mod:`.village`) is used three
    ways on each test scenario's noisy maps (the same maps, paired, as the village experiment):
    the entropy rule's single weight vector (§5, ``epsilon = 0.01``), :func:`cvar_plan` at
    several ``alpha``, and the maximum-entropy IRL baseline. Each path is judged on the true map:
    risk (3.15) on mud and length in metres.

(b) Active learning. From the training demonstrations, ``k`` rounds of: rank candidate queries
    (a grid of start/goal pairs on the whole village) by the expected drop in mud's entropy
    (:func:`suggest_demonstrations`), let a hidden demonstrator (its own weights, by default
    grass -2, asphalt 1, mud -2, Boltzmann-rational as in §2 with a seeded key) drive the top
    query (:func:`simulate_demonstration`), and update the exact posterior with that
    demonstration (:meth:`Posterior.update`: the soft values of every goal solved so far are
    kept, so a query towards such a goal costs no solve). Against random queries from the
    same candidates, several seeds.

Writes into the output folder: ``results.md``, ``plans.csv``, ``active.csv``,
``risk_vs_length.png`` and ``active_entropy.png``.

Run: ``rabrl beyond --out results/beyond`` (or
``python -m rabrl_jax.experiments.cvar_and_queries``).
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import numpy as np

ALPHAS = (0.05, 0.25, 0.5, 1.0)
HIDDEN_WEIGHTS = (-2.0, 1.0, -2.0)  # grass, asphalt, mud
NUM_SEEDS = 5
NUM_ROUNDS = 5
NUM_DRAWS = 32
CANDIDATE_POINTS = 3


def _posterior(mdp, demos, beta, values, step_cost):
    import rabrl_jax as rj

    space = rj.RewardSpace(values, mdp.num_features)
    return rj.discrete_posterior(
        mdp, list(demos), space, beta=beta, prior=rj.priors.modified_uniform(), step_cost=step_cost
    )


def risk_vs_length(vil, *, num_runs, seed=0, alphas=ALPHAS, progress=False):
    """Part (a): plan every (scenario, run) with the entropy rule, CVaR at ``alphas`` and maxent.

    Returns:
      ``(records, paths)``: one dict per (scenario, model, run) with risk, length, the path's
      posterior-mean cost and CVaR_0.1 on the true map, and the LP statistics; paths keyed by
      (scenario, model).
    """
    from tqdm.auto import tqdm

    from rabrl_jax.experiments import village as vexp
    from rabrl_jax.nav.costmap import costmap
    from rabrl_jax.nav.cvar_planner import cvar_plan
    from rabrl_jax.nav.metrics import path_length, risk
    from rabrl_jax.nav.path_risk import cvar, path_costs
    from rabrl_jax.nav.planning import plan
    from rabrl_jax.scenarios.village import noisy_mdp

    fits = vexp.fit_models(vil)
    ref = max(vexp.VALUES)
    post = _posterior(
        vil.training_mdp(), vil.scenario.demos, vexp.BETA, vexp.VALUES, fits["step_cost"]
    )
    scen = vil.scenario
    true = scen.mdp
    danger = scen.dangerous_index
    ss = np.random.SeedSequence([seed, 8])  # the village experiment's noisy maps
    rngs = [np.random.default_rng(s) for s in ss.spawn(len(scen.tests) * num_runs)]
    models = ["entropy rule", "maxent"] + [f"cvar {a:g}" for a in alphas]
    records, paths = [], {}
    bar = tqdm(total=len(scen.tests) * num_runs, desc="plans", disable=not progress)
    for ti, test in enumerate(scen.tests):
        for k in range(num_runs):
            noisy = noisy_mdp(vil, rngs[ti * num_runs + k])
            for model in models:
                extra = {}
                if model.startswith("cvar"):
                    a = float(model.split()[1])
                    res = cvar_plan(noisy, post, test.start, test.goal, alpha=a, reference=ref)
                    cells = res.path
                    extra = {
                        "lp_gap": res.objective - res.lp_bound,
                        "flow_share": res.flow_share,
                        "lp_seconds": res.seconds,
                    }
                else:
                    w = fits["rabrl-uniform" if model == "entropy rule" else "maxent"]["weights"]
                    cells = plan(costmap(noisy, w, c_min=1.0, reference=ref), test.start, test.goal)
                sup_w = post.weights
                c = path_costs(true, sup_w, cells, reference=ref)
                p = post.prob
                records.append(
                    {
                        "scenario": test.name,
                        "model": model,
                        "run": k,
                        "risk": risk(cells, true.features_np, danger),
                        "length_m": path_length(cells, true.resolution),
                        "mean_cost": float(p @ c),
                        "cvar_0.1": cvar(c, p, 0.1),
                        **extra,
                    }
                )
                paths.setdefault((test.name, model), []).append(cells)
            bar.update(1)
    bar.close()
    return records, paths, models, post


def active_learning(
    vil,
    *,
    num_seeds=NUM_SEEDS,
    num_rounds=NUM_ROUNDS,
    num_draws=NUM_DRAWS,
    points=CANDIDATE_POINTS,
    hidden=HIDDEN_WEIGHTS,
    progress=False,
):
    """Part (b): active vs random queries; one record per (strategy, seed, round).

    Round 0 is the posterior of the training demonstrations. Each later round adds one
    demonstration by the hidden demonstrator of the chosen query.
    """
    import jax
    from tqdm.auto import tqdm

    import rabrl_jax as rj
    from rabrl_jax.engine.mdp.simulate import simulate_demonstration
    from rabrl_jax.engine.query_ranking import candidate_grid, suggest_demonstrations
    from rabrl_jax.experiments import village as vexp

    mdp = vil.scenario.mdp
    mud = vil.scenario.dangerous_index
    space = rj.RewardSpace(vexp.VALUES, mdp.num_features)
    c = rj.default_step_cost(mdp, space, vexp.BETA)
    post0 = rj.discrete_posterior(
        mdp, list(vil.scenario.demos), space, beta=vexp.BETA,
        prior=rj.priors.modified_uniform(), step_cost=c, keep_values=True,
    )  # fmt: skip
    cands = candidate_grid(mdp, points=points)
    w_true = np.asarray(hidden, np.float64)
    k_true = int(np.argmin(np.abs(space.values - w_true[mud])))
    records = []
    bar = tqdm(total=2 * num_seeds * num_rounds, desc="rounds", disable=not progress)

    def record(strategy, seed, rnd, post, query, demo):
        marg = post.marginals()
        h = post.entropy()
        w_ra = rj.risk_averse_weights(post, vexp.EPSILON)
        on_mud = (
            0
            if demo is None
            else int(np.sum(mdp.features_np[demo.cells[:, 0], demo.cells[:, 1], mud] >= 0.5))
        )  # noqa: E501
        records.append(
            {
                "strategy": strategy,
                "seed": seed,
                "round": rnd,
                "H_grass": float(h[0]),
                "H_asphalt": float(h[1]),
                "H_mud": float(h[mud]),
                "P_mud_true": float(marg[mud, k_true]),
                "w_mud": float(w_ra[mud]),
                "query": "" if query is None else f"{query[0]}->{query[1]}",
                "demo_moves": 0 if demo is None else len(demo) - 1,
                "demo_mud_cells": on_mud,
            }
        )

    for seed in range(num_seeds):
        key = jax.random.key(1000 + seed)
        rng = np.random.default_rng(1000 + seed)
        for strategy in ("active", "random"):
            post = post0
            record(strategy, seed, 0, post, None, None)
            for rnd in range(1, num_rounds + 1):
                k_round = jax.random.fold_in(key, rnd)
                if strategy == "active":
                    ranked = suggest_demonstrations(
                        mdp, post, cands, num_samples=num_draws,
                        key=jax.random.fold_in(k_round, 1), features=[mud],
                    )  # fmt: skip
                    q = (ranked[0].start, ranked[0].goal)
                else:
                    q = cands[int(rng.integers(len(cands)))]
                demo = simulate_demonstration(
                    mdp, w_true, q[0], q[1], beta=vexp.BETA, step_cost=c,
                    key=jax.random.fold_in(k_round, 2),
                )  # fmt: skip
                post = post.update(mdp, demo)  # a goal solved before costs no solve
                record(strategy, seed, rnd, post, q, demo)
                bar.update(1)
    bar.close()
    return records, cands


def _table(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(x) for x in r) + " |" for r in rows]
    return "\n".join(lines)


def _write_csv(path: Path, records):
    keys = list(records[0].keys())
    for r in records:
        for k in r:
            if k not in keys:
                keys.append(k)
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(records)


def plan_rows(records, models, tests):
    rows = []
    for t in tests:
        for m in models:
            rs = [r for r in records if r["scenario"] == t and r["model"] == m]
            risk = np.array([r["risk"] for r in rs])
            ln = np.array([r["length_m"] for r in rs])
            mc = np.array([r["mean_cost"] for r in rs])
            cv = np.array([r["cvar_0.1"] for r in rs])
            gap = [r["lp_gap"] for r in rs if "lp_gap" in r]
            sec = [r["lp_seconds"] for r in rs if "lp_seconds" in r]
            rows.append(
                [
                    t,
                    m,
                    f"{risk.mean():.3f} ± {risk.std(ddof=1) if risk.size > 1 else 0.0:.3f}",
                    f"{ln.mean():.2f}",
                    f"{mc.mean():.2f}",
                    f"{cv.mean():.2f}",
                    f"{max(gap):.2g}" if gap else "",
                    f"{np.mean(sec):.2f}" if sec else "",
                ]
            )
    return rows


PLAN_HEADER = [
    "scenario",
    "planner",
    "risk (mud)",
    "length (m)",
    "E[C] (true map)",
    "CVaR_0.1[C]",
    "max LP gap",
    "LP s",
]


def active_rows(records, num_rounds):
    rows = []
    for rnd in range(num_rounds + 1):
        row = [str(rnd)]
        for s in ("active", "random"):
            h = np.array([r["H_mud"] for r in records if r["strategy"] == s and r["round"] == rnd])
            p = np.array(
                [r["P_mud_true"] for r in records if r["strategy"] == s and r["round"] == rnd]
            )
            row += [f"{h.mean():.3f} [{h.min():.3f}, {h.max():.3f}]", f"{p.mean():.3f}"]
        rows.append(row)
    return rows


ACTIVE_HEADER = [
    "round",
    "H(mud) active: mean [min, max]",
    "P(w_mud = true) active",
    "H(mud) random: mean [min, max]",
    "P(w_mud = true) random",
]


def figures(out: Path, plan_records, models, tests, act_records, num_rounds):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    markers = dict(zip(tests, "os^Dv", strict=False))
    for k, m in enumerate(models):
        for t in tests:
            rs = [r for r in plan_records if r["model"] == m and r["scenario"] == t]
            x = np.array([r["length_m"] for r in rs])
            y = np.array([r["risk"] for r in rs])
            ax.scatter(  # a small length offset per planner keeps coinciding paths visible
                x + 0.08 * (k - len(models) / 2),
                y,
                facecolors="none",
                edgecolors=f"C{k}",
                marker=markers[t],
                s=60,
                linewidths=1.2,
            )
    for k, m in enumerate(models):
        ax.scatter([], [], color=f"C{k}", marker="s", label=m)
    for t in tests:
        ax.scatter([], [], facecolors="none", edgecolors="black", marker=markers[t], label=t)
    ax.set_xlabel("path length on the true map (m)")
    ax.set_ylabel("risk: fraction of path states on mud")
    ax.set_title(
        "risk vs path length, every noisy-map run (marker: scenario, colour: planner)\n"
        "x offset 0.08 m per planner (legend order): equal paths form a row of markers",
        fontsize=8,
    )
    for crossing in (False, True):  # name the planners of each cluster
        group = [
            m
            for m in models
            if (np.mean([r["risk"] for r in plan_records if r["model"] == m]) > 0) == crossing
        ]
        rs = [r for r in plan_records if r["model"] in group]
        if rs:
            x = (min if crossing else max)(r["length_m"] for r in rs)
            y = np.mean([r["risk"] for r in rs])
            text = ("through mud: " if crossing else "mud-free: ") + ", ".join(group)
            ax.annotate(text, (x, y), xytext=(0, 14 if not crossing else -18),
                        textcoords="offset points", ha="right" if not crossing else "left",
                        fontsize=7)  # fmt: skip
    ax.set_ylim(-0.08, 1.0)
    ax.legend(fontsize=7, ncol=2, loc="upper right")
    fig.tight_layout()
    fig.savefig(out / "risk_vs_length.png", dpi=120)
    plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6))
    rounds = np.arange(num_rounds + 1)
    for k, s in enumerate(("active", "random")):
        for ax, key, label in (
            (axes[0], "H_mud", "normalised entropy of w_mud"),
            (axes[1], "P_mud_true", "posterior P(w_mud = hidden value)"),
        ):
            seeds = sorted({r["seed"] for r in act_records})
            y = np.array(
                [
                    [next(r[key] for r in act_records if r["strategy"] == s and r["seed"] == sd
                          and r["round"] == rd) for rd in rounds]
                    for sd in seeds
                ]
            )  # fmt: skip
            for row in y:
                ax.plot(rounds, row, "-", color=f"C{k}", alpha=0.25, lw=0.8)
            ax.plot(rounds, y.mean(0), "o-", color=f"C{k}", lw=2, label=f"{s} (mean of {len(y)})")
            ax.set_xlabel("round (demonstrations added)")
            ax.set_ylabel(label)
            ax.set_xticks(rounds)
    axes[0].legend(fontsize=8)
    axes[0].set_ylim(-0.02, 1.02)
    axes[1].set_ylim(-0.02, 1.02)
    fig.suptitle("active (expected entropy drop of mud) vs random queries; thin: seeds", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "active_entropy.png", dpi=120)
    plt.close(fig)


def run(
    out_dir,
    *,
    small: bool = False,
    seed: int = 0,
    num_seeds: int | None = None,
    num_rounds: int | None = None,
    alphas=ALPHAS,
    num_draws: int | None = None,
    points: int = CANDIDATE_POINTS,
    progress: bool = True,
) -> dict:
    """Run both parts and write tables and figures into ``out_dir``.

    Args:
      out_dir: output folder (created).
      small: the reduced village, 1 noisy run per scenario, 1 seed, 2 rounds, 8 draws.
      seed: the village generator's and the map noise's seed.
      num_seeds: active-learning seeds (default 5, small 1).
      num_rounds: active-learning rounds (default 5, small 2).
      alphas: the CVaR levels of part (a).
      num_draws: Monte Carlo draws per candidate (default 32, small 8).
      points: candidate cells per side of the query grid.
      progress: progress bars.

    Returns:
      A dict with ``plans`` and ``active`` (the records), ``models``, ``markdown``, ``seconds``
      and ``out_dir``.
    """
    from rabrl_jax.scenarios import village

    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    vil = village.generate(seed, small=small)
    num_runs = 1 if small else 5
    seeds = (1 if small else NUM_SEEDS) if num_seeds is None else int(num_seeds)
    rounds = (2 if small else NUM_ROUNDS) if num_rounds is None else int(num_rounds)
    if seeds < 1 or rounds < 1:
        raise ValueError("num_seeds and num_rounds must be >= 1")
    tests = [t.name for t in vil.scenario.tests]
    t1 = time.perf_counter()
    plan_records, _, models, post = risk_vs_length(
        vil, num_runs=num_runs, seed=seed, alphas=alphas, progress=progress
    )
    t_plans = time.perf_counter() - t1
    t1 = time.perf_counter()
    draws = (8 if small else NUM_DRAWS) if num_draws is None else int(num_draws)
    act_records, cands = active_learning(
        vil, num_seeds=seeds, num_rounds=rounds, num_draws=draws, points=points, progress=progress
    )
    t_active = time.perf_counter() - t1
    _write_csv(out / "plans.csv", plan_records)
    _write_csv(out / "active.csv", act_records)
    figures(out, plan_records, models, tests, act_records, rounds)
    first = [r["query"] for r in act_records if r["strategy"] == "active" and r["round"] == 1]
    seconds = time.perf_counter() - t0
    md = "\n".join(
        [
            f"# Beyond the entropy rule ({'small' if small else 'full'} village)",
            "",
            f"Posterior: {post.weights.shape[0]} weight vectors, {int(np.sum(post.prob > 1e-9))} "
            f"with mass > 1e-9; entropies (grass, asphalt, mud) "
            + ", ".join(f"{h:.3f}" for h in post.entropy())
            + f". {num_runs} noisy-map runs per scenario. Runtime {seconds:.0f} s "
            f"(plans {t_plans:.0f} s, active learning {t_active:.0f} s).",
            "",
            "## (a) Risk and path length per planner (mean over runs)",
            "",
            _table(PLAN_HEADER, plan_rows(plan_records, models, tests)),
            "",
            "## (b) Mud's entropy per round: active vs random queries",
            "",
            f"{len(cands)} candidate start/goal pairs ({points}x{points} grid), "
            f"hidden demonstrator weights (grass, asphalt, mud) = {list(HIDDEN_WEIGHTS)}, "
            f"{seeds} seeds, {draws} Monte Carlo draws per candidate. "
            f"First active query per seed: {', '.join(first)}.",
            "",
            _table(ACTIVE_HEADER, active_rows(act_records, rounds)),
            "",
        ]
    )
    (out / "results.md").write_text(md)
    return {
        "plans": plan_records,
        "active": act_records,
        "markdown": md,
        "seconds": seconds,
        "out_dir": out,
        "models": models,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="CVaR planning and active queries (§11).")
    p.add_argument("--out", default="results/beyond")
    p.add_argument("--small", action="store_true")
    p.add_argument("--seeds", type=int, default=None)
    p.add_argument("--rounds", type=int, default=None)
    a = p.parse_args(argv)
    res = run(a.out, small=a.small, num_seeds=a.seeds, num_rounds=a.rounds)
    print(res["markdown"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
