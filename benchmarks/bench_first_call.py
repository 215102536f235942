"""Compilations of a first exact posterior in a fresh process, and solves of a reward space
with features absent from the map (full space against the distinct likelihoods).

Prints, for one first :func:`rabrl_jax.discrete_posterior` call on a 32x32 random map (three
demonstrations, ``|W| = 4``, ``D = 3``): the number of XLA programs compiled and the seconds
spent compiling (JAX's ``/jax/core/compile/backend_compile_duration`` events), the wall time
of the call, and whether a precision warning was given. Then, for ``D = 10`` with 5 features
absent from a 10x10 map (``|W| = 4``, one demonstration): the solves and the time of the
reduced solve against the full ``4^10`` space solved by
:func:`rabrl_jax.engine.exact.solve_batch` (same numbers: the largest difference of the
log-posteriors is printed).

Usage::

    PYTHONPATH=. python benchmarks/bench_first_call.py            # both parts
    PYTHONPATH=. python benchmarks/bench_first_call.py --compiles # the first part only

Each part runs in a fresh child process (so that nothing is compiled yet); pass
``--tree DIR`` to run the first part against another checkout (a baseline) in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

from _machine import machine  # the script's own folder

_FIRST_CALL = r"""
import json, logging, sys, time, warnings
import jax, numpy as np
events, programs = [], []
jax.monitoring.register_event_duration_secs_listener(
    lambda name, secs, **kw: events.append((name, secs)))
class _Names(logging.Handler):
    def emit(self, record):
        m = record.getMessage()
        if m.startswith("Finished XLA compilation of "):
            programs.append(m[len("Finished XLA compilation of "):].split(" in ")[0])
jax.config.update("jax_log_compiles", True)
logging.getLogger("jax").addHandler(_Names())
import rabrl_jax as rj
rng = np.random.default_rng(0)
phi = np.eye(3)[rng.integers(0, 3, (32, 32))]
mdp = rj.GridMDP(phi, connectivity=4)
space = rj.RewardSpace([-2, -1, 0, 1], 3)
c = rj.default_step_cost(mdp, space, 2.0)
key = jax.random.key(0)
ends = [((0, 0), (31, 31)), ((31, 0), (0, 31)), ((0, 15), (31, 16))]
demos = [rj.simulate_demonstration(mdp, [0.0, -1.0, -2.0], s, g, beta=2.0, step_cost=c,
         key=jax.random.fold_in(key, i)) for i, (s, g) in enumerate(ends)]
events.clear()
programs.clear()
t0 = time.perf_counter()
with warnings.catch_warnings(record=True) as rec:
    warnings.simplefilter("always")
    post = rj.discrete_posterior(mdp, demos, space, beta=2.0,
                                 prior=rj.priors.modified_uniform())
wall = time.perf_counter() - t0
comp = [s for n, s in events if n.endswith("backend_compile_duration")]
msgs = [str(r.message) for r in rec if "precision" in str(r.message)]
big = sorted(set(p for p in programs if not p.startswith(("jit(stage", "jit(convert"))))
print(json.dumps({"programs": len(comp), "compile_s": sum(comp), "wall_s": wall, "big": big,
                  "precision_warning": msgs[0][:120] if msgs else None}))
"""

_REDUCED = r"""
import json, time
import numpy as np
from scipy.special import logsumexp
import rabrl_jax as rj
from rabrl_jax.engine import exact
from rabrl_jax.engine.devices import resolve_devices
rng = np.random.default_rng(0)
phi = np.zeros((10, 10, 10))
phi[..., :5] = np.eye(5)[rng.integers(0, 5, (10, 10))]  # features 5..9 absent from the map
mdp = rj.GridMDP(phi)
demos = [rj.Demonstration([(5, c) for c in range(10)])]
space = rj.RewardSpace([-2, -1, 0, 1], 10)
prior = rj.priors.dirichlet(np.linspace(1.5, 3.0, 10))  # does not factorise
kw = dict(beta=0.3, prior=prior, step_cost=3.0)
rj.discrete_posterior(mdp, demos, space, **kw)  # compile
t0 = time.perf_counter()
post = rj.discrete_posterior(mdp, demos, space, **kw)
t_red = time.perf_counter() - t0
est = rj.estimate_sweep(mdp, demos, space, betas=[0.3])
arrays = rj.engine.mdp.demo_arrays(mdp, demos)
thetas = 0.3 * space.weights
devs = resolve_devices(None)
chunk = exact.budget.chunk_size_for(mdp, 1, 1 << 30, len(devs))
exact.solve_batch(mdp, arrays, thetas[:chunk], 3.0, mdp.static(), chunk=chunk, devices=devs)
t0 = time.perf_counter()
full = exact.solve_batch(mdp, arrays, thetas, 3.0, mdp.static(), chunk=chunk, devices=devs)
t_full = time.perf_counter() - t0
joint = full.ll.sum(1) + prior.log_prob(space)
lp = joint - logsumexp(joint)
fin = np.isfinite(lp)
print(json.dumps({"full_solves": space.size, "reduced_solves": est.num_rows,
                  "full_s": t_full, "reduced_s": t_red,
                  "max_abs_diff_log_prob": float(np.max(np.abs(post.log_prob[fin] - lp[fin]))),
                  "same_zeros": bool(np.array_equal(np.isfinite(post.log_prob), fin))}))
"""


def _child(code: str, tree: str) -> dict:
    env = dict(os.environ, PYTHONPATH=os.path.abspath(tree))
    out = subprocess.run(  # run outside any checkout: ``-c`` puts the cwd first on the path
        [sys.executable, "-c", code], env=env, capture_output=True, text=True,
        cwd=tempfile.gettempdir(),
    )  # fmt: skip
    if out.returncode:
        raise RuntimeError(f"the child failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tree", default=None, help="a baseline checkout for the first part")
    ap.add_argument("--compiles", action="store_true", help="only the first part")
    ap.add_argument("--reduced", action="store_true", help="only the second part")
    args = ap.parse_args()
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    print("machine:", machine())
    print(f"load average at start: {os.getloadavg()[0]:.1f}")
    trees = [("this tree", here)] + ([("baseline", args.tree)] if args.tree else [])
    for name, tree in [] if args.reduced else trees:
        t0 = time.perf_counter()
        r = _child(_FIRST_CALL, tree)
        print(
            f"first discrete_posterior, 32x32, 3 demos ({name}): {r['programs']} programs "
            f"compiled, {r['compile_s']:.1f} s compiling, {r['wall_s']:.1f} s wall; precision "
            f"warning: {r['precision_warning']}; solver programs: {', '.join(r['big'])}  "
            f"[child {time.perf_counter() - t0:.0f} s]"
        )
    if args.compiles:
        return
    r = _child(_REDUCED, here)
    print(
        f"D = 10, 5 features absent, |W| = 4: full {r['full_solves']} solves {r['full_s']:.2f} s, "
        f"reduced {r['reduced_solves']} solves {r['reduced_s']:.3f} s "
        f"({r['full_solves'] / r['reduced_solves']:.0f}x fewer solves, "
        f"{r['full_s'] / r['reduced_s']:.0f}x less time); max |log p diff| "
        f"{r['max_abs_diff_log_prob']:.2g}, same zeros: {r['same_zeros']}"
    )


if __name__ == "__main__":
    main()
