"""``rabrl sweep``: a ``beta x epsilon`` grid search on a scenario.

    rabrl sweep village-small --betas 0.1:1.0:10 --epsilons 0.0:0.5:11 --values -2,-1,0,1 \\
        --store runs/store --out runs/sweep

writes into ``OUT``:

- ``sweep.npz``: betas, epsilons, values, the log posterior ``[B, N]``, marginals, entropies,
  weights ``[B, E, D]``, and risk and path length ``[B, E, T]``;
- ``sweep.csv``: one row per ``(beta, epsilon)``: each feature's selected weight and entropy,
  and the mean risk and path length over the scenario's tests;
- ``tests.csv``: risk and path length per test;
- PNG heatmaps over ``beta x epsilon``: ``weight_<terrain>.png``, ``entropy_<terrain>.png``,
  and ``risk.png`` / ``path_length.png`` when the scenario has tests and a dangerous terrain.

With ``--store`` an interrupted run resumes where it stopped.
"""

from __future__ import annotations

import csv
import os
import sys

import numpy as np

from rabrl_jax.cli.args import allow_number_lists, parse_numbers

PRIORS = ("modified-uniform", "uniform")


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "sweep",
        help="beta x epsilon grid search: posterior, risk-averse weights, risk",
        description=(
            "Exact posterior for every beta (one batched pass over all devices), risk-averse "
            "weights for every (beta, epsilon), and planned risk on the scenario's tests. "
            "Writes a CSV table and PNG heatmaps."
        ),
    )
    p.add_argument("scenario", help="scenario .yaml, folder, or built-in name (village-small)")
    p.add_argument("--betas", required=True, help="START:STOP:COUNT or a comma list")
    p.add_argument("--epsilons", required=True, help="START:STOP:COUNT or a comma list")
    p.add_argument("--values", default="-2,-1,0,1", help="the value set W (default -2,-1,0,1)")
    p.add_argument(
        "--prior",
        choices=PRIORS,
        default="modified-uniform",
        help="prior over the weight vectors (modified-uniform)",
    )
    p.add_argument("--step-cost", type=float, default=None, help="c (default: from the bound)")
    p.add_argument("--store", default=None, help="directory of the resumable chunk store")
    p.add_argument("--out", default=None, help="output directory (default sweep-<scenario>)")
    p.add_argument(
        "--memory-budget", type=float, default=1024.0, help="MiB per device (default 1024)"
    )
    p.add_argument("--devices", type=int, default=None, help="use the first N devices")
    p.add_argument(
        "--host-devices",
        type=int,
        default=None,
        help="split the CPU into N JAX host devices (default: JAX's default)",
    )
    p.add_argument(
        "--max-minutes", type=float, default=None, help="refuse if the estimate is longer"
    )
    p.add_argument(
        "--process",
        default=None,
        metavar="I/N",
        help="share the sweep between N processes through --store (this is process I)",
    )
    p.add_argument("--float64", action="store_true", help="solve in float64")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    allow_number_lists(p)  # "--values -2,-1,0,1" and "--betas -1:1:5" are values
    p.set_defaults(run=run)


def run(args) -> int:
    if args.host_devices is not None:
        if args.host_devices < 1:
            raise ValueError(f"--host-devices must be >= 1, got {args.host_devices}")
        from rabrl_jax.engine.devices import use_host_devices

        use_host_devices(args.host_devices)  # a no-op once the backend has started
        import jax

        got = len(jax.devices("cpu"))
        if got != args.host_devices:
            print(
                f"rabrl sweep: warning: --host-devices {args.host_devices} had no effect (the JAX "
                f"backend had already started, with {got}); set JAX_NUM_CPU_DEVICES="
                f"{args.host_devices} in the environment instead",
                file=sys.stderr,
            )
    betas = parse_numbers(args.betas, "--betas")
    epsilons = parse_numbers(args.epsilons, "--epsilons")
    values = parse_numbers(args.values, "--values", min_count=2)
    processes = None
    if args.process is not None:
        try:
            i, n = (int(v) for v in args.process.split("/"))
        except ValueError:
            raise ValueError(f"bad --process {args.process!r}: use I/N, e.g. 0/4") from None
        processes = (i, n)
    if not (args.memory_budget > 0):
        raise ValueError(f"--memory-budget must be positive, got {args.memory_budget}")

    import jax
    import jax.numpy as jnp

    from rabrl_jax.engine import priors
    from rabrl_jax.engine.posterior import RewardSpace
    from rabrl_jax.engine.sweep import estimate_sweep, sweep
    from rabrl_jax.nav.evaluation import PathEvaluator
    from rabrl_jax.scenarios import load_scenario

    if args.float64:
        jax.config.update("jax_enable_x64", True)
    scen = load_scenario(args.scenario, dtype=jnp.float64 if args.float64 else jnp.float32)
    space = RewardSpace(values, scen.mdp.num_features)
    prior = priors.modified_uniform() if args.prior == "modified-uniform" else priors.uniform()
    out = args.out or f"sweep-{scen.name}"
    evaluate = None
    if scen.tests and scen.dangerous is not None:
        evaluate = PathEvaluator(
            scen.mdp, scen.tests, scen.dangerous_index, reference=float(space.values.max())
        )
    budget = int(args.memory_budget * 2**20)
    est = estimate_sweep(
        scen.mdp,
        scen.demos,
        space,
        betas=betas,
        devices=args.devices,
        memory_budget=budget,
        processes=processes,
    )
    print(f"rabrl sweep {scen.name}: {est.summary()}", flush=True)
    try:
        res = sweep(
            scen.mdp,
            scen.demos,
            space,
            betas=betas,
            epsilons=epsilons,
            prior=prior,
            step_cost=args.step_cost,
            store=args.store,
            devices=args.devices,
            memory_budget=budget,
            evaluate=evaluate,
            max_seconds=None if args.max_minutes is None else 60.0 * args.max_minutes,
            processes=processes,
            progress=not args.no_progress,
        )
    except KeyboardInterrupt:
        if args.store:
            print(
                f"rabrl sweep: the finished chunks are in {args.store}: run the same command "
                f"again to resume",
                file=sys.stderr,
            )
        raise
    os.makedirs(out, exist_ok=True)
    files = write_outputs(res, scen.terrains, out, title=scen.name)
    s = res.stats
    print(
        f"rabrl sweep: {s.computed_chunks} chunk(s) solved, {s.loaded_rows} rows from the store, "
        f"{s.seconds:.1f} s; wrote {', '.join(os.path.basename(f) for f in files)} to {out}"
    )
    return 0


def write_outputs(res, terrains, out: str, title: str = "") -> list[str]:
    """Write the CSV tables and heatmaps of a :class:`rabrl_jax.engine.sweep.SweepResult`.

    Returns:
      The paths written.
    """
    files = []
    path = os.path.join(out, "sweep.npz")
    arrays = {
        "betas": res.betas,
        "epsilons": res.epsilons,
        "values": res.values,
        "log_prob": res.posterior.log_prob,
        "marginals": res.marginals,
        "entropy": res.entropy,
        "weights": res.weights,
        "step_cost": np.float64(res.posterior.step_cost),
    }
    if res.risk is not None:
        arrays.update(risk=res.risk, path_length=res.path_length)
    np.savez_compressed(path, terrains=np.array(terrains), **arrays)
    files.append(path)
    rows = res.rows(terrains)
    path = os.path.join(out, "sweep.csv")
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    files.append(path)
    if res.risk is not None:
        path = os.path.join(out, "tests.csv")
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["beta", "epsilon", "test", "risk", "path_length"])
            for b, beta in enumerate(res.betas):
                for e, eps in enumerate(res.epsilons):
                    for t, name in enumerate(res.test_names):
                        w.writerow([beta, eps, name, res.risk[b, e, t], res.path_length[b, e, t]])
        files.append(path)
    E = res.epsilons.size
    lo, hi = float(res.values.min()), float(res.values.max())
    maps = {}
    for i, n in enumerate(terrains):
        maps[f"weight_{n}"] = (res.weights[..., i], f"selected weight of {n}", "coolwarm", lo, hi)
        ent = np.repeat(res.entropy[:, None, i], E, axis=1)
        maps[f"entropy_{n}"] = (ent, f"normalised entropy of {n}", "viridis", 0.0, 1.0)
    if res.risk is not None:
        maps["risk"] = (res.risk.mean(-1), "risk (mean over tests)", "magma", 0.0, 1.0)
        length = res.path_length.mean(-1)
        maps["path_length"] = (length, "path length m (mean)", "cividis", None, None)
    for name, (grid, label, cmap, vmin, vmax) in maps.items():
        path = os.path.join(out, f"{name}.png")
        heatmap(
            grid, res.betas, res.epsilons, label, path, cmap=cmap, vmin=vmin, vmax=vmax, title=title
        )
        files.append(path)
    return files


def heatmap(
    grid, betas, epsilons, label: str, path: str, *, cmap="viridis", vmin=None, vmax=None, title=""
):
    """A ``[B, E]`` heatmap (beta up, epsilon across) written as a PNG."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    grid = np.asarray(grid, np.float64)
    fig, ax = plt.subplots(figsize=(1.2 + 0.45 * len(epsilons), 1.2 + 0.35 * len(betas)))
    try:
        im = ax.imshow(
            grid,
            origin="lower",
            aspect="auto",
            cmap=cmap,
            interpolation="nearest",
            vmin=vmin,
            vmax=vmax,
        )
        ax.set_xticks(range(len(epsilons)), [f"{v:g}" for v in epsilons], rotation=90)
        ax.set_yticks(range(len(betas)), [f"{v:.3g}" for v in betas])
        ax.set_xlabel("epsilon")
        ax.set_ylabel("beta")
        ax.set_title(f"{title}: {label}" if title else label, fontsize=9)
        fig.colorbar(im, ax=ax, label=label)
        fig.tight_layout()
        fig.savefig(path, dpi=100)
    finally:
        plt.close(fig)
