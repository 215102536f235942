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
import textwrap
import warnings

import numpy as np

from rabrl_jax.cli.args import allow_number_lists, check_out_dir, parse_numbers
from rabrl_jax.cli.shared import add_model_options, add_progress_option, model_from_args, note


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "sweep",
        help="beta x epsilon grid search: posterior, risk-averse weights, risk",
        description=(
            "Exact posterior for every beta (one batched pass over all devices), risk-averse "
            "weights for every (beta, epsilon), and planned risk on the scenario's tests. "
            "Writes a CSV table and PNG heatmaps. Unless --step-cost is given, the whole grid "
            "uses one step cost, the default for the largest beta (the convergence bound "
            "beta_max max(W) + log|A| + margin, §2), so that every weight vector and every "
            "beta is scored under the same c and they compare fairly; 'rabrl fit' uses the "
            "default for its own beta, so its c (and weights) can differ from the sweep's row "
            "of that beta: pass the same --step-cost to both to compare."
        ),
    )
    g = add_model_options(p, beta=False)
    g.add_argument(
        "--betas",
        required=True,
        help="demonstrator confidences: START:STOP:COUNT or a comma list (distinct, sorted "
        "ascending for the tables)",
    )
    g.add_argument(
        "--epsilons",
        required=True,
        help="acceptable risks of the entropy rule: START:STOP:COUNT or a comma list",
    )
    p.add_argument(
        "--step-cost",
        type=float,
        default=None,
        help="c (default: from the bound for the largest beta, one c for the whole grid)",
    )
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
    add_progress_option(p)
    allow_number_lists(p)  # "--values -2,-1,0,1" and "--betas -1:1:5" are values
    p.set_defaults(run=run)


def _host_devices(n: int | None) -> None:
    """Ask JAX for ``n`` CPU devices (warn when the backend had already started)."""
    if n is None:
        return
    if n < 1:
        raise ValueError(f"--host-devices must be >= 1, got {n}")
    from rabrl_jax.engine.devices import use_host_devices

    with warnings.catch_warnings():  # its warning is said below, in the command's terms
        warnings.simplefilter("ignore", RuntimeWarning)
        use_host_devices(n)  # a no-op once the backend has started
    import jax

    got = len(jax.devices("cpu"))
    if got != n:
        print(
            f"rabrl sweep: warning: --host-devices {n} had no effect (the JAX backend had "
            f"already started, with {got}); set JAX_NUM_CPU_DEVICES={n} in the environment "
            f"instead",
            file=sys.stderr,
        )


def _processes(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise ValueError(f"bad --process {text!r}: use I/N, e.g. 0/4") from None
    return i, n


def _grid(text: str, name: str) -> np.ndarray:
    """The values of ``--betas`` / ``--epsilons``, distinct, sorted ascending (a note says so
    when they were given in another order: the heatmaps' axes and the tables ascend).

    Raises:
      ValueError: on a malformed list or a repeated value.
    """
    v = parse_numbers(text, name)
    u = np.unique(v)
    if u.size != v.size:
        rep = ", ".join(f"{x:g}" for x in u[np.unique(v, return_counts=True)[1] > 1])
        raise ValueError(f"bad {name} {text!r}: repeated value(s) {rep}")
    if np.any(np.diff(v) < 0):
        print(f"rabrl sweep: note: {name} sorted ascending: {', '.join(f'{x:g}' for x in u)}")
    return u


def _check(args):
    """Every option before any work; returns ``(betas, epsilons, model, processes)``."""
    betas = _grid(args.betas, "--betas")
    epsilons = _grid(args.epsilons, "--epsilons")
    model = model_from_args(args)
    processes = _processes(args.process)
    if not (args.memory_budget > 0):
        raise ValueError(f"--memory-budget must be positive, got {args.memory_budget}")
    if np.any(betas < 0):
        raise ValueError(f"--betas must be >= 0, got {betas.min():g}")
    if np.any((epsilons < 0) | (epsilons > 1)):
        bad = epsilons[(epsilons < 0) | (epsilons > 1)][0]
        raise ValueError(f"--epsilons must be in [0, 1], got {bad:g}")
    if args.step_cost is not None and not np.isfinite(args.step_cost):
        raise ValueError(f"--step-cost must be finite, got {args.step_cost}")
    if args.max_minutes is not None and not (args.max_minutes > 0):
        raise ValueError(f"--max-minutes must be > 0, got {args.max_minutes}")
    if args.devices is not None and args.devices < 1:  # was "devices=0, but 1 local ..."
        raise ValueError(f"--devices must be >= 1, got {args.devices}")
    if args.out is not None:
        check_out_dir(args.out)
    if args.store is not None:
        check_out_dir(args.store, "--store")
        from rabrl_jax.engine.sweep.store import check_folder

        check_folder(args.store)  # a folder that is not a store: before the estimate
    return betas, epsilons, model, processes


def run(args) -> int:
    _host_devices(args.host_devices)
    betas, epsilons, model, processes = _check(args)
    values = model.values

    import jax
    import jax.numpy as jnp

    from rabrl_jax.engine.reward_space import RewardSpace, default_step_cost
    from rabrl_jax.engine.sweep import ExecutionSettings, estimate_sweep, sweep
    from rabrl_jax.nav.evaluation import PathEvaluator
    from rabrl_jax.scenarios import load_scenario

    if args.float64:
        jax.config.update("jax_enable_x64", True)
    scen = load_scenario(args.scenario, dtype=jnp.float64 if args.float64 else jnp.float32)
    out = str(check_out_dir(args.out or f"sweep-{scen.name}"))
    note(args, f"{betas.size} beta(s) x {epsilons.size} epsilon(s): estimating the work ...")
    space = RewardSpace(values, scen.mdp.num_features)
    if args.step_cost is None:
        step_cost = default_step_cost(scen.mdp, space, betas)
        c_source = f"the default for the largest beta, {betas.max():g}, for every beta"
    else:
        step_cost, c_source = float(args.step_cost), "given"
    prior = model.log_prior()
    evaluate = None
    if scen.tests and scen.dangerous is not None:
        reference = float(space.values.max())
        evaluate = PathEvaluator(scen.mdp, scen.tests, scen.dangerous_index, reference)
    settings = ExecutionSettings(
        devices=args.devices,
        memory_budget=int(args.memory_budget * 2**20),
        max_seconds=None if args.max_minutes is None else 60.0 * args.max_minutes,
        processes=processes,
        progress=not args.no_progress,
    )
    est = estimate_sweep(scen.mdp, scen.demos, space, betas=betas, settings=settings)
    print(f"rabrl sweep {scen.name}: {est.summary()}", flush=True)
    print(f"rabrl sweep {scen.name}: step cost {step_cost:.3f} ({c_source})", flush=True)
    try:
        res = sweep(
            scen.mdp,
            scen.demos,
            space,
            betas=betas,
            epsilons=epsilons,
            prior=prior,
            step_cost=args.step_cost,  # None: sweep takes the same default itself
            store=args.store,
            evaluate=evaluate,
            settings=settings,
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
    for name, spec in heatmap_specs(res, terrains).items():
        path = os.path.join(out, f"{name}.png")
        grid, label, unit, cmap, vmin, vmax = spec
        heatmap(
            grid,
            res.betas,
            res.epsilons,
            label,
            path,
            cmap=cmap,
            vmin=vmin,
            vmax=vmax,
            title=title,
            unit=unit,
        )
        files.append(path)
    return files


def heatmap_specs(res, terrains) -> dict:
    """``{file stem: (grid [B, E], title, colour-bar label, colour map, vmin, vmax)}`` of every
    heatmap of a sweep."""
    E = res.epsilons.size
    lo, hi = float(res.values.min()), float(res.values.max())
    maps = {}
    for i, n in enumerate(terrains):
        label = f"risk-averse weight of {n}"
        maps[f"weight_{n}"] = (res.weights[..., i], label, "weight", "coolwarm", lo, hi)
        ent = np.repeat(res.entropy[:, None, i], E, axis=1)
        label = f"normalised entropy of {n}"
        unit = "normalised entropy (0 certain, 1 uniform)"
        maps[f"entropy_{n}"] = (ent, label, unit, "viridis", 0.0, 1.0)
    if res.risk is not None:
        label = "risk: fraction of the planned path on the dangerous terrain (mean over tests)"
        maps["risk"] = (res.risk.mean(-1), label, "risk (fraction)", "magma", 0.0, 1.0)
        length = res.path_length.mean(-1)
        label = "planned path length (mean over tests)"
        maps["path_length"] = (length, label, "path length (m)", "cividis", None, None)
    return maps


def heatmap(
    grid,
    betas,
    epsilons,
    label: str,
    path: str,
    *,
    cmap="viridis",
    vmin=None,
    vmax=None,
    title="",
    unit: str | None = None,
):
    """A ``[B, E]`` heatmap (beta up, epsilon across) written as a PNG, with a colour bar and,
    when the grid is small enough to read, each cell's value; ``unit`` labels the colour bar
    (default ``label``)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    grid = np.asarray(grid, np.float64)
    B, E = grid.shape
    width = min(max(6.0, 2.5 + 0.55 * E), 16.0)
    height = min(max(4.2, 1.8 + 0.4 * B), 12.0)
    fig, ax = plt.subplots(figsize=(width, height))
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
        xs = _tick_positions(E)
        ys = _tick_positions(B)
        ax.set_xticks(xs, [f"{epsilons[k]:g}" for k in xs], rotation=90 if E > 12 else 0)
        ax.set_yticks(ys, [f"{betas[k]:.3g}" for k in ys])
        ax.set_xlabel("epsilon (acceptable risk)")
        ax.set_ylabel("beta (demonstrator confidence)")
        text = textwrap.fill(label, width=int(8 * width))
        ax.set_title(f"{title}\n{text}" if title else text, fontsize=10)
        if B * E <= 150:
            _annotate(ax, grid, im)
        fig.colorbar(im, ax=ax).set_label(unit or label)
        fig.tight_layout()
        fig.savefig(path, dpi=120)
    finally:
        plt.close(fig)


def _tick_positions(n: int, most: int = 12) -> list[int]:
    step = max(1, -(-n // most))
    return list(range(0, n, step))


def _annotate(ax, grid, im) -> None:
    """Each cell's value, in black or white by the cell's brightness."""
    for (b, e), v in np.ndenumerate(grid):
        if not np.isfinite(v):
            continue
        r, g, bl, _ = im.cmap(im.norm(v))
        ink = "black" if 0.299 * r + 0.587 * g + 0.114 * bl > 0.5 else "white"
        ax.text(e, b, f"{v:.2g}", ha="center", va="center", fontsize=7, color=ink)
