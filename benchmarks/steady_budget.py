"""Where the steady 32x32 posterior call's time goes, and the floor the stopping rule sets.

The steady call of ``bench_latency.py --section steps`` (32x32, 64 vectors of ``{-2, -1, 0,
1}^3``, 3 goals, beta 0.3, the default step cost), taken apart in one process:

1. the call itself, best and median of ``--calls``: the host's work before the results are
   fetched, the wait for the device, the fetch and the host's work after it (``jax.device_get``
   wrapped for the measurement);
2. the Jacobi solver's sweeps: per (vector, goal) pair as the library stops it, and as run in
   its sub-batches (a sub-batch runs until its slowest pair has converged);
3. the sweeps the fixed point needs at the solver's tolerance on every reachable cell (§2:
   ``|V_n - V*| / max(1, |V*|) < tol``), from an independent float64 log-space soft value
   iteration in numpy from ``V = -inf`` (the iterates the linear-domain solver follows), and
   those a perfect stopping rule would run in the same sub-batches, checking every 1, 8, 16
   or 32 sweeps;
4. one sweep alone (the solver's padded multiply-add kernel in a ``fori_loop``, vmapped over
   the sub-batch), microseconds per pair and sweep;
5. the floor: a perfect rule's sweeps at that speed plus the host's work, against the call.

    python benchmarks/steady_budget.py
    taskset -c 0 python benchmarks/steady_budget.py   # one core: no two-thread split
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine  # noqa: E402

OFFSETS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]
SIZE, LENGTHS, GOALS, VALUES, BETA = 32, (25, 17, 22), 3, (-2, -1, 0, 1), 0.3


def time_call(call, calls: int) -> dict:
    """Best and median of ``calls`` steady calls, each split at the fetch."""
    import jax

    marks = {}
    fetch = jax.device_get

    def timed_get(x):
        marks["dispatched"] = time.perf_counter()
        x = jax.block_until_ready(x)
        marks["ready"] = time.perf_counter()
        y = fetch(x)
        marks["fetched"] = time.perf_counter()
        return y

    rows = []
    jax.device_get = timed_get
    try:
        for _ in range(calls):
            t0 = time.perf_counter()
            call()
            t1 = time.perf_counter()
            d, r, f = marks["dispatched"], marks["ready"], marks["fetched"]
            rows.append((t1 - t0, d - t0, r - d, f - r, t1 - f))
    finally:
        jax.device_get = fetch
    rows.sort()
    names = ["call", "host before fetch", "device wait", "fetch", "host after"]
    best, med = rows[0], rows[len(rows) // 2]
    return {n: (1e3 * b, 1e3 * m) for n, b, m in zip(names, best, med, strict=True)}


def solver_sweeps(rj, mdp, demos, thetas, step_cost) -> np.ndarray:
    """``[n, G]`` sweeps the library's solver runs for each pair, alone."""
    from rabrl_jax.engine.mdp.evaluate import soft_values

    return np.array(
        [
            [
                int(soft_values(mdp, tuple(d[-1]), w, beta=BETA, step_cost=step_cost).num_iters)
                for d in demos
            ]
            for w in thetas
        ]
    )


def needed_sweeps(phi, demos, thetas, step_cost, tol, sweeps: int = 400) -> np.ndarray:
    """``[n, G]`` sweeps after which every later iterate is within ``tol`` of the fixed point
    (relative, every reachable cell), float64 log-space iteration from ``-inf``, rounded up to
    the two-sweep changes the solver compares (``+ 2``)."""
    from scipy.special import logsumexp

    H, W = phi.shape[:2]
    out = np.zeros((len(thetas), len(demos)), np.int64)
    for gi, d in enumerate(demos):
        g = tuple(d[-1])
        for wi, w in enumerate(thetas):
            r = BETA * phi @ np.asarray(w, float) - step_cost
            v = np.full((H, W), -np.inf)
            v[g] = 0.0
            its = []
            for _ in range(sweeps):
                vp = np.pad(v, 1, constant_values=-np.inf)
                q = np.stack([vp[1 + a : 1 + a + H, 1 + b : 1 + b + W] for a, b in OFFSETS])
                v = r + logsumexp(q, axis=0)
                v[g] = 0.0
                its.append(v)
            ref = its[-1]
            scale = np.maximum(1.0, np.abs(ref))
            n = len(its) - 1
            while n >= 0 and np.all(np.isfinite(its[n])):
                if (np.abs(its[n] - ref) / scale).max() >= tol:
                    break
                n -= 1
            out[wi, gi] = n + 2
    return out


def in_sub_batches(per_pair: np.ndarray, width: int, every: int = 1) -> int:
    """Pair-sweeps run when pairs ``p = i * G + g`` go ``width`` at a time, each sub-batch
    until its slowest pair stops, checking every ``every`` sweeps."""
    p = per_pair.reshape(-1)
    p = np.concatenate([p, np.repeat(p[-1:], -len(p) % width)]).reshape(-1, width)
    return int((np.ceil(p.max(axis=1) / every) * every * width).sum())


def sweep_us(width: int, shape, reps: int = 30) -> float:
    """Microseconds per pair and sweep of the solver's padded multiply-add sweep, alone."""
    import jax
    import jax.numpy as jnp

    H, W = shape

    def sweep(zp, k, goal):
        nz = [jax.lax.slice(zp, (1 + a, 1 + b), (1 + a + H, 1 + b + W)) for a, b in OFFSETS]
        s = k[0] * nz[0]
        for ka, za in zip(k[1:], nz[1:], strict=True):
            s = s + ka * za
        return jnp.pad(jnp.minimum(s, 1e18) + goal, 1)

    n = 98
    f = jax.jit(
        jax.vmap(lambda z, k, g: jax.lax.fori_loop(0, n, lambda _, z: sweep(z, k, g), z, unroll=7))
    )
    rng = np.random.default_rng(0)
    z = jnp.asarray(rng.random((width, H + 2, W + 2)), jnp.float32)
    k = [jnp.asarray(rng.random((width, H, W)) / 8, jnp.float32) for _ in OFFSETS]
    g = jnp.zeros((width, H, W), jnp.float32)
    f(z, k, g).block_until_ready()
    best = float("inf")
    for _ in range(reps):
        t = time.perf_counter()
        f(z, k, g).block_until_ready()
        best = min(best, time.perf_counter() - t)
    return 1e6 * best / n / width


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--calls", type=int, default=40, help="steady calls timed (40)")
    args = ap.parse_args()
    import warnings

    warnings.simplefilter("ignore")
    from _latency_sections import posterior_call, problem

    import rabrl_jax as rj
    from rabrl_jax.engine import budget

    print("machine:", machine())
    phi, demos = problem(SIZE, LENGTHS, GOALS)
    mdp = rj.GridMDP(phi)
    space = rj.RewardSpace(list(VALUES), phi.shape[-1])
    step_cost = rj.default_step_cost(mdp, space, beta=BETA)
    thetas = [np.array(w, float) for w in itertools.product(VALUES, repeat=phi.shape[-1])]
    st = mdp.static()
    width = budget.sub_batch_for(mdp, st)
    call = posterior_call(rj, SIZE, LENGTHS, GOALS, list(VALUES))
    call()
    parts = time_call(call, args.calls)
    print(f"\nsteady call ({SIZE}x{SIZE}, {len(thetas)} vectors, {GOALS} goals), ms:")
    print("| part | best call | median call |\n|---|---|---|")
    for name, (b, m) in parts.items():
        print(f"| {name} | {b:.2f} | {m:.2f} |")

    done = solver_sweeps(rj, mdp, demos, thetas, step_cost)
    need = needed_sweeps(phi, demos, thetas, step_cost, float(st.tol))
    run = in_sub_batches(done, width)
    print(f"\npair-sweeps (sub-batches of {width} pairs; tol {float(st.tol):g}):")
    print("| stopping | per pair | in sub-batches |\n|---|---|---|")
    print(f"| the solver (its estimate, checks every 32) | {done.sum()} | {run} |")
    for every in (1, 8, 16, 32):
        print(
            f"| perfect, checks every {every} | {need.sum() if every == 1 else ''} | "
            f"{in_sub_batches(need, width, every)} |"
        )
    print(f"needed per pair: mean {need.mean():.1f}, {need.min()}-{need.max()} sweeps")

    us = sweep_us(width, mdp.bucket_shape)
    perfect = in_sub_batches(need, width)
    host = parts["host before fetch"][0] + parts["host after"][0] + parts["fetch"][0]
    print(f"\none sweep alone: {us:.3f} us per pair and sweep")
    print(f"the solver's sweeps at that speed: {run * us / 1e3:.2f} ms")
    print(f"a perfect rule's sweeps at that speed: {perfect * us / 1e3:.2f} ms")
    print(
        f"floor (perfect rule's sweeps + the host's work, nothing else): "
        f"{perfect * us / 1e3 + host:.2f} ms against the best call {parts['call'][0]:.2f} ms"
    )
    print("load at the end:", " ".join(f"{x:.1f}" for x in os.getloadavg()))


if __name__ == "__main__":
    main()
