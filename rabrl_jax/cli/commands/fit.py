"""``rabrl fit``: learn risk-averse weights on a scenario and write its costmap (§4-7).

    rabrl fit SCENARIO [--beta 0.3] [--epsilon 0.01] [--values -2,-1,0,1] [--out DIR] [--mcmc]

Prints the posterior marginals (3.13), normalised entropies (3.14) and the risk-averse weights
(§5), and writes ``DIR/costmap.{pgm,yaml}`` (ROS map-server convention, §7) and
``DIR/weights.yaml``. ``DIR`` defaults to ``fit-<scenario name>``.
"""

from __future__ import annotations

import math

import numpy as np

from rabrl_jax.cli.args import allow_number_lists, check_count, check_out_dir


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "fit",
        help="posterior, entropies and risk-averse weights on a scenario; writes a costmap",
        description=(
            "Exact posterior over W^D (or MCMC with --mcmc), marginal entropies, risk-averse "
            "weights, and the costmap in the ROS map-server format."
        ),
    )
    p.add_argument("scenario", help="scenario .yaml, folder, or built-in name, e.g. village")
    p.add_argument("--beta", type=float, default=0.3, help="demonstrator confidence (0.3)")
    p.add_argument("--epsilon", type=float, default=0.01, help="acceptable risk (0.01)")
    p.add_argument("--values", default="-2,-1,0,1", help="the value set W (-2,-1,0,1)")
    p.add_argument("--step-cost", type=float, default=None, help="c (default: from the bound)")
    p.add_argument("--out", default=None, help="output folder (default fit-<scenario>)")
    p.add_argument("--mcmc", action="store_true", help="sample the continuous posterior")
    p.add_argument("--num-samples", type=int, default=500, help="MCMC samples per chain")
    p.add_argument("--num-warmup", type=int, default=300, help="MCMC warm-up steps")
    p.add_argument("--seed", type=int, default=0, help="MCMC seed")
    p.add_argument(
        "--max-minutes",
        type=float,
        default=60.0,
        help="refuse an exact posterior estimated to take longer (60)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    allow_number_lists(p)
    p.set_defaults(run=run)


def parse_values(text: str) -> np.ndarray:
    """``"-2,-1,0,1"`` -> ``[-2, -1, 0, 1]``.

    Raises:
      ValueError: on a malformed list.
    """
    try:
        v = np.array([float(x) for x in str(text).split(",") if x.strip()], np.float64)
    except ValueError:
        raise ValueError(f"bad --values {text!r}: use a comma list such as -2,-1,0,1") from None
    if v.size < 2 or not np.all(np.isfinite(v)):
        raise ValueError(f"bad --values {text!r}: need at least 2 finite values")
    return v


def _check(args) -> None:
    if not (math.isfinite(args.beta) and args.beta >= 0):
        raise ValueError(f"--beta must be >= 0, got {args.beta}")
    if not (0.0 <= args.epsilon <= 1.0):
        raise ValueError(f"--epsilon must be in [0, 1], got {args.epsilon}")
    if not (args.max_minutes > 0):
        raise ValueError(f"--max-minutes must be > 0, got {args.max_minutes}")
    if args.mcmc:
        check_count(args.num_samples, "--num-samples", 1)
        check_count(args.num_warmup, "--num-warmup", 0)
        check_count(args.seed, "--seed", 0)
    if args.step_cost is not None and not math.isfinite(args.step_cost):
        raise ValueError(f"--step-cost must be finite, got {args.step_cost}")
    if args.out is not None:
        check_out_dir(args.out)


def _print_table(names, values, marg, ent, weights) -> None:
    head = f"{'feature':<12}" + "".join(f"{'P(' + format(v, 'g') + ')':>9}" for v in values)
    print(head + f"{'entropy':>9}{'weight':>9}")
    for i, n in enumerate(names):
        row = f"{n:<12}" + "".join(f"{p:9.3f}" for p in marg[i])
        print(row + f"{ent[i]:9.3f}{weights[i]:9.3f}")


PROGRESS_SECONDS = 10.0
"""Show a progress bar (and the estimate) for exact posteriors estimated to take longer."""


def _exact(rj, scen, space, c, args):
    est = rj.estimate_sweep(scen.mdp, list(scen.demos), space, betas=[args.beta])
    long = est.seconds > PROGRESS_SECONDS
    if long and est.seconds <= 60.0 * args.max_minutes:
        print(f"rabrl fit {scen.name}: {est.summary()}", flush=True)
    return rj.discrete_posterior(
        scen.mdp,
        list(scen.demos),
        space,
        beta=args.beta,
        prior=rj.priors.modified_uniform(),
        step_cost=c,
        progress=long and not args.no_progress,
        max_seconds=60.0 * args.max_minutes,
    )


def run(args) -> int:
    import yaml

    import rabrl_jax as rj
    from rabrl_jax.nav.costmap import costmap, unobserved
    from rabrl_jax.nav.costmap_files import save_costmap
    from rabrl_jax.scenarios import load_scenario

    _check(args)
    values = parse_values(args.values)
    scen = load_scenario(args.scenario)
    out = check_out_dir(args.out or f"fit-{scen.name}")
    mdp = scen.mdp
    space = rj.RewardSpace(values, mdp.num_features)
    c = rj.default_step_cost(mdp, space, args.beta) if args.step_cost is None else args.step_cost
    c_source = "given" if args.step_cost is not None else f"default for beta={args.beta:g}"
    if args.mcmc:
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
        post = result
    else:
        post = _exact(rj, scen, space, c, args)
    marg = np.asarray(post.marginals())
    ent = rj.normalized_entropy(marg)
    weights = np.asarray(rj.risk_averse_weights(post, args.epsilon), np.float64)
    kind = "MCMC" if args.mcmc else "exact posterior"
    print(
        f"rabrl fit {scen.name}: {kind}, beta={args.beta:g}, epsilon={args.epsilon:g}, "
        f"W={values.tolist()}, step cost {c:.3f} ({c_source}), {len(scen.demos)} demonstrations"
    )
    _print_table(scen.terrains, np.asarray(post.values), marg, ent, weights)
    unknown = unobserved(mdp)
    cost = costmap(
        mdp,
        weights,
        c_min=1.0,
        reference=float(values.max()),
        unknown=unknown,
        unknown_reward=float(min(values.min(), weights.min())),  # as a flagged feature
    )
    ypath = save_costmap(
        out / "costmap", cost, mdp.passable_np, mdp.resolution, mdp.origin, unknown=unknown
    )
    meta = {
        "scenario": scen.name,
        "terrains": list(scen.terrains),
        "weights": [float(w) for w in weights],
        "entropy": [float(h) for h in ent],
        "beta": float(args.beta),
        "epsilon": float(args.epsilon),
        "values": [float(v) for v in values],
        "step_cost": float(c),
        "method": "mcmc" if args.mcmc else "discrete",
        "unknown_cells": int(unknown.sum()),
    }
    (out / "weights.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    print(f"wrote {ypath}, {ypath.with_suffix('.pgm')} and {out / 'weights.yaml'}")
    return 0
