"""``rabrl beyond``: what the exact posterior gives beyond the entropy rule, on the village (§11).

    rabrl beyond [--out results/beyond] [--small] [--part NAME ...] [--seeds 5] [--rounds 5]

Three parts, each in a sub-folder of ``--out`` with its ``results.md``, CSV tables and figures:

- ``cvar-queries`` (:mod:`rabrl_jax.experiments.cvar_and_queries`): risk vs path length for the
  entropy rule, CVaR plans at several alpha and the maxent baseline on the three test
  scenarios' noisy maps; active vs random demonstration queries with a hidden demonstrator.
- ``risk-layers`` (:mod:`rabrl_jax.experiments.risk_layers_report`): a NavFn-like Dijkstra on
  the posterior's CVaR layer against :func:`rabrl_jax.cvar_plan` (risk, length, CVaR).
- ``operator`` (:mod:`rabrl_jax.experiments.operator_loop`): the active loop's time per round
  with :meth:`Posterior.update` against a refit, and operator questions against demonstrations
  (mud's entropy after each, per minute of the operator's time).

``--part`` (repeatable) runs only the named parts; ``--seeds`` and ``--rounds`` apply to
``cvar-queries``.
"""

from __future__ import annotations

import importlib
from pathlib import Path

PARTS = {
    "cvar-queries": "cvar_and_queries",
    "risk-layers": "risk_layers_report",
    "operator": "operator_loop",
}
"""The parts of the report: ``--part`` name -> module of :mod:`rabrl_jax.experiments`."""


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "beyond",
        help="CVaR plans, risk layers, active queries, update and operator questions (§11)",
        description=(
            "On the built-in village: risk vs path length of the entropy rule, CVaR plans and "
            "the maxent baseline; active vs random demonstration queries; Dijkstra on the CVaR "
            "layer vs cvar_plan; Posterior.update vs a refit; questions vs demonstrations."
        ),
    )
    p.add_argument("--out", default="results/beyond", help="output folder (results/beyond)")
    p.add_argument("--small", action="store_true", help="the reduced village, 1 seed, 2 rounds")
    p.add_argument(
        "--part",
        action="append",
        choices=sorted(PARTS),
        default=None,
        help="run only this part (repeatable; default: all three)",
    )
    p.add_argument("--seeds", type=int, default=None, help="active-learning seeds (5)")
    p.add_argument("--rounds", type=int, default=None, help="active-learning rounds (5)")
    p.add_argument("--no-progress", action="store_true", help="no progress notes or bars")
    p.set_defaults(run=run)


def run(args) -> int:
    from rabrl_jax.cli.args import check_count, check_out_dir

    for name, v in (("--seeds", args.seeds), ("--rounds", args.rounds)):
        if v is not None:
            check_count(v, name, 1)
    check_out_dir(args.out)
    parts = [p for p in PARTS if args.part is None or p in args.part]
    total = 0.0
    for part in parts:
        module = importlib.import_module(f"rabrl_jax.experiments.{PARTS[part]}")
        kwargs = dict(small=args.small, progress=not args.no_progress)
        if part == "cvar-queries":
            kwargs.update(num_seeds=args.seeds, num_rounds=args.rounds)
        res = module.run(str(Path(args.out) / part), **kwargs)
        print(res["markdown"])
        print(f"wrote {part} to {res['out_dir']} in {res['seconds']:.1f} s\n", flush=True)
        total += float(res["seconds"])
    print(f"rabrl beyond: {len(parts)} part(s) in {total:.1f} s")
    return 0
