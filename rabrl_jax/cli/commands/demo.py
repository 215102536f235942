"""``rabrl demo``: the village reward-learning experiment (§8), tables printed.

    rabrl demo [--out results/village] [--small] [--seed 0]

Runs :mod:`rabrl_jax.experiments.village` (three models, three test scenarios, five
noisy-map runs each) and writes its Markdown/CSV tables and PNG figures into ``--out``.
"""

from __future__ import annotations

from rabrl_jax import experiments
from rabrl_jax.cli.args import check_count, check_out_dir


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "demo",
        help="run the village experiment (RABRL vs maxent IRL) and print its tables",
        description=(
            "Train RABRL (modified uniform and Dirichlet priors) and the maxent IRL baseline on "
            "the built-in village, plan every test scenario on noisy maps, and write tables "
            "(Markdown + CSV) and figures (PNG) into the output folder."
        ),
    )
    p.add_argument("--out", default="results/village", help="output folder (results/village)")
    p.add_argument("--small", action="store_true", help="the reduced village with 1 run")
    p.add_argument("--seed", type=int, default=0, help="village and map-noise seed (0)")
    p.add_argument("--no-progress", action="store_true", help="no progress notes or bars")
    p.set_defaults(run=run)


def run(args) -> int:
    check_count(args.seed, "--seed", 0)
    check_out_dir(args.out)
    exp = experiments.village
    res = exp.run(args.out, small=args.small, seed=args.seed, progress=not args.no_progress)
    print(res["markdown"])
    print(f"wrote tables and figures to {res['out_dir']} in {res['seconds']:.1f} s")
    return 0
