"""Benchmark of the CVaR planner (§11.1): LP size and time.

Cases: 64x64 and 128x128 8-connected maps (random one-hot terrain, 10 % obstacles), with 64
(``D = 3``) and 4096 (``D = 6``) weight vectors of ``W = {-2, -1, 0, 1}`` carrying posterior
mass (Dirichlet(0.3) probabilities), corner to corner, ``alpha = 0.1``. For each: the flow
LP's rows, columns and non-zeros, the wall time of :func:`rabrl_jax.cvar_plan` with the default
column generation (master LP + Dijkstra pricing) and, for maps up to ``--flows-max`` cells a
side, with the full flow LP (``method="flows"``, HiGHS interior point), the gap between the
returned path's exact objective and the LP bound, and, in the same run, the baseline:
:func:`rabrl_jax.plan` (scikit-image MCP) on the posterior-mean costmap (what ``alpha = 1``
computes), and the ratios.

    python benchmarks/bench_cvar.py                 # all four cases
    python benchmarks/bench_cvar.py --cases 64:64   # one case
"""

from __future__ import annotations

import argparse
import itertools
import time

import numpy as np
from _machine import machine  # the script's own folder


def make_case(size: int, K: int, seed: int = 0):
    import rabrl_jax as rj

    D = {64: 3, 4096: 6}[K]
    rng = np.random.default_rng(seed)
    lab = rng.integers(0, D, (size, size))
    pas = rng.random((size, size)) > 0.1
    pas[0, 0] = pas[-1, -1] = True
    mdp = rj.GridMDP(np.eye(D)[lab], pas)
    w = np.array(list(itertools.product((-2.0, -1.0, 0.0, 1.0), repeat=D)))
    p = rng.dirichlet(np.full(len(w), 0.3))
    return mdp, (w, p)


def run_case(size: int, K: int, flows_max: int) -> dict:
    import rabrl_jax as rj

    mdp, sup = make_case(size, K)
    start, goal = (0, 0), (size - 1, size - 1)
    t = time.perf_counter()
    res = rj.cvar_plan(mdp, sup, start, goal, alpha=0.1, mass_tol=0.0)
    t_cvar = time.perf_counter() - t
    t_flows, shape, bound_flows = float("nan"), (0, 0, 0), float("nan")
    if size <= flows_max:
        t = time.perf_counter()
        fl = rj.cvar_plan(mdp, sup, start, goal, alpha=0.1, mass_tol=0.0, method="flows")
        t_flows = time.perf_counter() - t
        shape, bound_flows = fl.lp_shape, fl.lp_bound
    t = time.perf_counter()
    w, p = sup
    mean_cost = rj.costmap(mdp, p @ w, reference=res.reference)
    rj.plan(mean_cost, start, goal)
    t_base = time.perf_counter() - t
    rows, cols, nnz = shape
    return {
        "case": f"{size}x{size}, K={K}",
        "rows": rows,
        "cols": cols,
        "nnz": nnz,
        "cvar_s": t_cvar,
        "flows_s": t_flows,
        "bound_diff": bound_flows - res.lp_bound,
        "master": res.lp_shape,
        "gap": res.objective - res.lp_bound,
        "share": res.flow_share,
        "base_s": t_base,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="64:64,64:4096,128:64,128:4096", help="SIZE:K,...")
    ap.add_argument("--flows-max", type=int, default=64, help="largest side for the flow LP")
    a = ap.parse_args(argv)
    import scipy

    print("machine:", machine(f"scipy {scipy.__version__} (HiGHS)"))
    head = (
        f"{'case':<18}{'flow LP rows x cols, nnz':>28}{'columns s':>11}{'master':>16}"
        f"{'flows s':>9}{'bound diff':>11}{'obj - LP':>10}{'share':>7}{'MCP mean s':>12}"
        f"{'ratio':>8}"
    )
    print(head)
    for spec in a.cases.split(","):
        size, K = (int(x) for x in spec.split(":"))
        r = run_case(size, K, a.flows_max)
        lp = f"{r['rows']} x {r['cols']}, {r['nnz']}" if r["rows"] else "(skipped)"
        mr, mc, _ = r["master"]
        print(
            f"{r['case']:<18}{lp:>28}{r['cvar_s']:>11.2f}{f'{mr} x {mc}':>16}"
            f"{r['flows_s']:>9.2f}{r['bound_diff']:>11.1e}{r['gap']:>10.2g}{r['share']:>7.2f}"
            f"{r['base_s']:>12.3f}{r['cvar_s'] / r['base_s']:>7.0f}x",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
