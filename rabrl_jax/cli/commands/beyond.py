"""``rabrl beyond``: CVaR planning and active demonstration queries on the village (§11).

    rabrl beyond [--out results/beyond] [--small] [--seeds 5] [--rounds 5]

Runs :mod:`rabrl_jax.experiments.cvar_and_queries`: (a) risk vs path length for the entropy
rule, CVaR plans at several alpha and the maxent baseline on the three test scenarios' noisy
maps; (b) active vs random demonstration queries with a hidden demonstrator, mud's entropy per
round.
Writes ``results.md``, CSV tables and PNG figures into ``--out``.
"""

from __future__ import annotations


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "beyond",
        help="CVaR planning and active queries on the village (§11), tables and figures",
        description=(
            "Risk vs path length of the entropy rule, CVaR plans and the maxent baseline, and "
            "active vs random demonstration queries, on the built-in village."
        ),
    )
    p.add_argument("--out", default="results/beyond", help="output folder (results/beyond)")
    p.add_argument("--small", action="store_true", help="the reduced village, 1 seed, 2 rounds")
    p.add_argument("--seeds", type=int, default=None, help="active-learning seeds (5)")
    p.add_argument("--rounds", type=int, default=None, help="active-learning rounds (5)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(run=run)


def run(args) -> int:
    from rabrl_jax.cli.args import check_count, check_out_dir
    from rabrl_jax.experiments import cvar_and_queries

    for name, v in (("--seeds", args.seeds), ("--rounds", args.rounds)):
        if v is not None:
            check_count(v, name, 1)
    check_out_dir(args.out)
    res = cvar_and_queries.run(
        args.out,
        small=args.small,
        num_seeds=args.seeds,
        num_rounds=args.rounds,
        progress=not args.no_progress,
    )
    print(res["markdown"])
    print(f"wrote tables and figures to {res['out_dir']} in {res['seconds']:.1f} s")
    return 0
