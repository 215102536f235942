"""``rabrl fit``: learn risk-averse weights on a scenario and write its costmap (§4-7).

    rabrl fit SCENARIO [--beta 0.3] [--epsilon 0.01] [--values -2,-1,0,1] [--out DIR] [--mcmc]
        [--alpha 0.1] [--float64]

Prints the posterior marginals (3.13), normalised entropies (3.14) and the risk-averse weights
(§5), and writes ``DIR/costmap.{pgm,yaml}`` (ROS map-server convention, §7), beside it the
posterior's risk layers ``DIR/costmap_cvar.{pgm,yaml}`` (each cell's ``CVaR_alpha`` cost,
:func:`rabrl_jax.cvar_costmap`) and ``DIR/costmap_uncertainty.{pgm,yaml}`` (the entropy of
each cell's cost, 0 sure .. 99 maximal, :func:`rabrl_jax.uncertainty_costmap`), all in the
nav2 raw encoding, and ``DIR/weights.yaml``. ``DIR`` defaults to ``fit-<scenario name>``.
"""

from __future__ import annotations

import numpy as np

from rabrl_jax.cli.args import allow_number_lists, check_count, check_out_dir, options_only_with
from rabrl_jax.cli.shared import (
    add_costmap_options,
    add_model_options,
    add_progress_option,
    check_costmap_options,
    check_fit_outputs,
    fit_posterior,
    write_fit_outputs,
)


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "fit",
        help="posterior, entropies and risk-averse weights on a scenario; writes a costmap",
        description=(
            "Exact posterior over W^D (or MCMC with --mcmc), marginal entropies, risk-averse "
            "weights, and the costmap in the ROS map-server format."
        ),
    )
    add_costmap_options(p, add_model_options(p))
    p.add_argument("--out", default=None, help="output folder (default fit-<scenario>)")
    p.add_argument("--mcmc", action="store_true", help="sample the continuous posterior")
    p.add_argument("--num-samples", type=int, default=None, help="MCMC samples per chain (500)")
    p.add_argument("--num-warmup", type=int, default=None, help="MCMC warm-up steps (300)")
    p.add_argument("--seed", type=int, default=None, help="MCMC seed (0)")
    p.add_argument(
        "--max-minutes",
        type=float,
        default=60.0,
        help="refuse an exact posterior estimated to take longer (60)",
    )
    p.add_argument(
        "--float64",
        action="store_true",
        help="compute in float64 (JAX x64): slower, for a check of float32 rounding",
    )
    add_progress_option(p)
    allow_number_lists(p)
    p.set_defaults(run=run)


MCMC_DEFAULTS = {"num_samples": 500, "num_warmup": 300, "seed": 0}
"""The defaults of the options that only apply with ``--mcmc``."""


def _check(args):
    """Check every option before any work; returns the :class:`~rabrl_jax.cli.shared.Model`."""
    model = check_costmap_options(args)
    if not (args.max_minutes > 0):
        raise ValueError(f"--max-minutes must be > 0, got {args.max_minutes}")
    options_only_with(args, MCMC_DEFAULTS, args.mcmc, "--mcmc")
    if args.mcmc:
        check_count(args.num_samples, "--num-samples", 1)
        check_count(args.num_warmup, "--num-warmup", 0)
        check_count(args.seed, "--seed", 0)
        if args.prior != "modified-uniform":
            raise ValueError("--prior applies to the exact posterior; --mcmc uses its box prior")
    if args.out is not None:
        check_out_dir(args.out)
    return model


def _print_table(names, values, marg, ent, weights) -> None:
    """The marginals, entropies and weights, one row per terrain; columns as wide as the
    widest entry (``P(1e+06)``) so that they never run together."""
    heads = ["P(" + format(v, "g") + ")" for v in values] + ["entropy", "weight"]
    cells = [
        [f"{p:.3f}" for p in marg[i]] + [f"{ent[i]:.3f}", f"{weights[i]:.3f}"]
        for i in range(len(names))
    ]
    widths = [max(len(h), *(len(r[j]) for r in cells)) + 2 for j, h in enumerate(heads)]
    first = max(12, *(len(n) + 2 for n in names))
    print(
        f"{'feature':<{first}}" + "".join(f"{h:>{w}}" for h, w in zip(heads, widths, strict=True))
    )
    for n, row in zip(names, cells, strict=True):
        print(f"{n:<{first}}" + "".join(f"{v:>{w}}" for v, w in zip(row, widths, strict=True)))


def _mcmc(scen, args, c: float, values):
    """The MCMC posterior (NUTS, 4 chains, the box prior of the bins), its summary printed."""
    mdp = scen.mdp
    try:
        from rabrl_jax.engine import mcmc
    except ModuleNotFoundError as e:
        if e.name != "rabrl_jax.engine.mcmc":
            raise
        raise ValueError("--mcmc needs rabrl_jax.engine.mcmc, which is not installed") from None
    import warnings

    import jax

    print(
        f"rabrl fit {scen.name}: MCMC (nuts, 4 chains x {args.num_samples} samples after "
        f"{args.num_warmup} warm-up steps; prior uniform on the bins' box); compiling and "
        "warming up ...",
        flush=True,
    )
    with warnings.catch_warnings():
        # the summary below prints each convergence warning once, as a WARNING line
        warnings.simplefilter("ignore", RuntimeWarning)
        result = mcmc.mcmc_posterior(
            mdp,
            list(scen.demos),
            beta=args.beta,
            prior=None,
            step_cost=c,
            num_chains=4,
            num_samples=args.num_samples,
            num_warmup=args.num_warmup,
            key=jax.random.PRNGKey(args.seed),
            bins=np.sort(values),
            progress=not args.no_progress,
        )
    print(result.summary(feature_names=list(scen.terrains)))
    return result


def _write_outputs(out, scen, args, post, weights, ent, values, c: float) -> None:
    """The costmap, its risk layers (an MCMC result's samples binned on ``values``) and
    ``out/weights.yaml`` (:func:`~rabrl_jax.cli.shared.write_fit_outputs`)."""
    meta = {
        "method": "mcmc" if args.mcmc else "discrete",
        "prior": "box" if args.mcmc else args.prior,
        "dtype": "float64" if args.float64 else "float32",
    }
    write_fit_outputs(
        out, scen, post, weights, ent, values, args=args, step_cost=c, meta=meta,
        bins=np.sort(values) if args.mcmc else None,
    )  # fmt: skip


def run(args) -> int:
    import rabrl_jax as rj
    from rabrl_jax.scenarios import load_scenario

    model = _check(args)
    values = model.values
    if args.float64:
        import jax

        jax.config.update("jax_enable_x64", True)
    dtype = np.float64 if args.float64 else np.float32
    scen = load_scenario(args.scenario, dtype=dtype)
    out = check_out_dir(args.out or f"fit-{scen.name}")
    check_fit_outputs(out, scen)
    mdp = scen.mdp
    space = rj.RewardSpace(values, mdp.num_features)
    c = rj.default_step_cost(mdp, space, args.beta) if args.step_cost is None else args.step_cost
    c_source = "given" if args.step_cost is not None else f"default for beta={args.beta:g}"
    if args.mcmc:
        post = _mcmc(scen, args, c, values)
    else:
        post = fit_posterior(
            scen, model, args=args, step_cost=c, max_seconds=60.0 * args.max_minutes
        )
    marg = np.asarray(post.marginals())
    ent = rj.normalized_entropy(marg)
    weights = np.asarray(rj.risk_averse_weights(post, args.epsilon), np.float64)
    kind = "MCMC" if args.mcmc else "exact posterior"
    print(
        f"rabrl fit {scen.name}: {kind}, beta={args.beta:g}, epsilon={args.epsilon:g}, "
        f"W={values.tolist()}, prior {args.prior if not args.mcmc else 'box'}, "
        f"{'float64' if args.float64 else 'float32'}, step cost {c:.3f} ({c_source}), "
        f"{len(scen.demos)} demonstrations"
    )
    _print_table(scen.terrains, np.asarray(post.values), marg, ent, weights)
    _write_outputs(out, scen, args, post, weights, ent, values, c)
    if scen.tests:
        cells = "; ".join(
            f"{t.name} {t.start[0]},{t.start[1]} -> {t.goal[0]},{t.goal[1]}" for t in scen.tests
        )
        print(f"tests (rabrl plan {args.scenario} --start R,C --goal R,C): {cells}")
    return 0
