"""Benchmark of ``Posterior.update`` against a full refit, in the same process.

For each case: the exact posterior of the training demonstrations is fitted once with
``keep_values=True``; then, timed (median of ``--repeats`` after one untimed call that
compiles): (known) an update with one more demonstration towards a goal already solved, from
another start; (new) an update with one demonstration towards a new goal; (refit)
``discrete_posterior`` on all demonstrations (training + the new goal's one, the work the
update replaces). Printed: the times, the ratios refit / update, the largest difference of
``log_prob`` between update and refit, and the machine.

Cases: ``village`` (the full village of §8, 50 x 88 cells, D = 3, W = {-2, -1, 0, 1}: 64
vectors, 4 training demonstrations, beta 0.3) and ``random`` (a 64 x 64 random map, D = 4:
256 vectors, 3 demonstrations).

    python benchmarks/bench_update.py [--repeats 5] [--cases village,random]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _machine import machine  # the script's own folder


def village_case():
    import jax

    import rabrl_jax as rj
    from rabrl_jax.experiments import village as vexp
    from rabrl_jax.scenarios import village

    vil = village.generate(0)
    mdp, demos = vil.scenario.mdp, list(vil.scenario.demos)
    space = rj.RewardSpace(vexp.VALUES, mdp.num_features)
    c = rj.default_step_cost(mdp, space, vexp.BETA)
    w = np.array([-2.0, 1.0, -2.0])
    H, W = mdp.shape
    known = rj.simulate_demonstration(
        mdp, w, demos[1].start, demos[0].goal, beta=vexp.BETA, step_cost=c,
        key=jax.random.key(1),
    )  # fmt: skip
    new = rj.simulate_demonstration(
        mdp, w, demos[0].start, _free_cell(mdp, (H // 2, W // 2)), beta=vexp.BETA, step_cost=c,
        key=jax.random.key(2),
    )  # fmt: skip
    return mdp, demos, space, dict(beta=vexp.BETA, step_cost=c), known, new


def _free_cell(mdp, cell):
    rr, cc = np.nonzero(mdp.passable_np)
    j = int(np.argmin((rr - cell[0]) ** 2 + (cc - cell[1]) ** 2))
    return int(rr[j]), int(cc[j])


def random_case(size=64, D=4, seed=0):
    import rabrl_jax as rj
    from rabrl_jax.engine.demonstrations import line_cells

    rng = np.random.default_rng(seed)
    phi = np.eye(D)[rng.integers(0, D, (size, size))]
    pas = rng.random((size, size)) > 0.1
    s = size - 1
    ends = [((2, 2), (s - 3, s - 10)), ((s - 2, 1), (1, s - 2)), ((s // 2, s // 2), (5, s - 5))]
    ends += [((s - 8, s // 2), (s - 3, s - 10)), ((3, s // 2), (s // 2 + 7, 4))]
    paths = [np.array(line_cells(a, b)) for a, b in ends]
    for p in paths:
        pas[tuple(p.T)] = True
    mdp = rj.GridMDP(phi, pas)
    space = rj.RewardSpace([-2.0, -1.0, 0.0, 1.0], D)
    return mdp, paths[:3], space, dict(beta=0.3), paths[3], paths[4]


def timed(fn, repeats):
    fn()  # compiles
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)), out


def run_case(name, case, repeats):
    import rabrl_jax as rj
    from rabrl_jax.engine.mdp import as_demo_list

    mdp, demos, space, kw, known, new = case
    prior = rj.priors.modified_uniform()
    post = rj.discrete_posterior(mdp, demos, space, prior=prior, keep_values=True, **kw)
    t_known, up_known = timed(lambda: post.update(mdp, known), repeats)
    t_new, up_new = timed(lambda: post.update(mdp, new), repeats)
    t_refit, refit = timed(
        lambda: rj.discrete_posterior(mdp, demos + [new], space, prior=prior, **kw), repeats
    )
    full_known = rj.discrete_posterior(mdp, demos + [known], space, prior=prior, **kw)
    err_known, err_new = (_max_diff(a.log_prob, b.log_prob) for a, b in
                          ((up_known, full_known), (up_new, refit)))  # fmt: skip
    print(
        f"{name:8s} {mdp.shape[0]}x{mdp.shape[1]} N={space.size:5d} M={len(demos)}+1 "
        f"G={len({d.goal for d in as_demo_list(demos)})}: "
        f"update(known goal) {t_known * 1e3:8.1f} ms  update(new goal) {t_new * 1e3:8.1f} ms  "
        f"refit {t_refit * 1e3:8.1f} ms  | refit/known {t_refit / t_known:7.1f}x  "
        f"refit/new {t_refit / t_new:5.2f}x  | max |dlog_prob| known {err_known:.1e}, new "
        f"{err_new:.1e} ({np.dtype(mdp.dtype).name})"
    )
    return {"known": t_known, "new": t_new, "refit": t_refit, "err": max(err_known, err_new)}


def _max_diff(a, b) -> float:
    f = np.isfinite(a) & np.isfinite(b)
    assert np.array_equal(np.isfinite(a), np.isfinite(b))
    return float(np.max(np.abs(a[f] - b[f])))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--cases", default="village,random")
    a = ap.parse_args(argv)

    print("machine:", machine())
    makers = {"village": village_case, "random": random_case}
    for name in a.cases.split(","):
        run_case(name, makers[name](), a.repeats)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
