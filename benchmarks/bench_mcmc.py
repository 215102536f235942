"""Benchmark of the MCMC posterior (§4).

Effective samples per second (minimum bulk ESS over features / sampling wall time after
compilation) of NUTS and MALA on a 64x64 map with D=3 and D=6, the time of the exact discrete
posterior for D=3 (|W|^D = 64 weight vectors) on the same map, and (``--grad``) the gradient
comparison quoted in ``rabrl_jax/mcmc.py``: the adjoint ``custom_vjp`` against ``jax.grad``
through a fixed ``K``-sweep value-iteration loop, at 64x64 and 128x128.

Usage::

    python benchmarks/bench_mcmc.py            # full: 4 chains x 1000 samples, 500 warm-up
    python benchmarks/bench_mcmc.py --quick    # 4 chains x 100 samples, 100 warm-up, D=3
    python benchmarks/bench_mcmc.py --quick --sampler mala   # one sampler only (or rwm)

Every configuration runs twice, with cold-started solves and with warm starts
(``mcmc_posterior(warm_start=True)``: each sampling step's value iterations start from the
values of the chain's last position, §11.4), and prints the ESS/s ratio.
    python benchmarks/bench_mcmc.py --grad     # also the gradient comparison
    python benchmarks/bench_mcmc.py --grad-only

Timings are wall times on whatever machine runs this (printed first); on a shared machine
they are noisy. On a 2-core CPU one NUTS iteration of 4 chains on 64x64 takes about 1.5 s
(every gradient is a cold-started value iteration), so ``--quick`` takes about 15 minutes and
the full run several hours there.
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np
from _machine import machine  # the script's own folder

import rabrl_jax as rj
from rabrl_jax.engine import mcmc
from rabrl_jax.engine.mdp import demo_arrays, demo_log_likelihood, reward_map

W_VALUES = (-2.0, -1.0, 0.0, 1.0)
BETA = 1.0
STEP_COST = 5.0  # keeps w_i up to ~2.9 inside the convergent region for one-hot features


def terrain_map(H: int, D: int, seed: int = 0) -> np.ndarray:
    """``[H, H, D]`` one-hot terrain classes from smoothed noise (blobs of terrain)."""
    rng = np.random.default_rng(seed)
    noise = rng.normal(size=(D, H, H))
    k = np.exp(-0.5 * (np.arange(-6, 7) / 3.0) ** 2)
    k /= k.sum()
    for _ in range(2):
        noise = np.apply_along_axis(lambda v: np.convolve(v, k, mode="same"), 1, noise)
        noise = np.apply_along_axis(lambda v: np.convolve(v, k, mode="same"), 2, noise)
    cls = np.argmax(noise, axis=0)
    return np.eye(D)[cls]


def line_demo(start, goal) -> rj.Demonstration:
    """An 8-connected path from ``start`` to ``goal``: diagonal moves first, then straight."""
    r, c = start
    cells = [(r, c)]
    while (r, c) != tuple(goal):
        r += int(np.sign(goal[0] - r))
        c += int(np.sign(goal[1] - c))
        cells.append((r, c))
    return rj.Demonstration(cells)


def problem(H: int, D: int):
    mdp = rj.GridMDP(terrain_map(H, D), dtype=jnp.float32)
    g1, g2 = (H - 4, H - 4), (3, H - 5)
    demos = [
        line_demo((2, 2), g1),
        line_demo((H // 2, 1), g1),
        line_demo((H - 3, 2), g2),
        line_demo((H // 2, H // 3), g2),
    ]
    return mdp, demos


def bench_mcmc(quick: bool, samplers=("nuts", "mala")) -> None:
    S, Wm = (100, 100) if quick else (1000, 500)
    print(f"\nMCMC on 64x64, 4 demonstrations, 2 goals, beta={BETA}, step cost {STEP_COST}, ")
    print(f"prior GaussianPrior(0, 1), 4 chains x {S} samples, {Wm} warm-up, float32")
    print(
        f"{'D':>3} {'sampler':>8} {'warm':>5} {'ESS/s':>9} {'min ESS':>8} {'max R-hat':>9} "
        f"{'sample s':>9} {'warm-up s':>9} {'compile s':>9} {'grads/sample':>12} "
        f"{'accept':>7} {'div':>4}"
    )
    for D in (3,) if quick else (3, 6):
        mdp, demos = problem(64, D)
        for sampler in samplers:
            ess = {}
            for warm in (False, True):
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)
                    res = mcmc.mcmc_posterior(
                        mdp,
                        demos,
                        beta=BETA,
                        prior=mcmc.GaussianPrior(0.0, 1.0),
                        step_cost=STEP_COST,
                        num_chains=4,
                        num_samples=S,
                        num_warmup=Wm,
                        key=jax.random.key(0),
                        sampler=sampler,
                        warm_start=warm,
                    )
                d = res.diagnostics
                ess[warm] = res.ess_per_second()
                print(
                    f"{D:>3} {sampler:>8} {str(warm):>5} {res.ess_per_second():>9.1f} "
                    f"{d.ess_bulk.min():>8.0f} {d.rhat.max():>9.3f} {d.sampling_seconds:>9.2f} "
                    f"{d.warmup_seconds:>9.2f} {d.compile_seconds:>9.2f} "
                    f"{d.grad_evals.mean() / S:>12.1f} {d.acceptance_rate.mean():>7.2f} "
                    f"{int(d.divergences.sum()):>4}",
                    flush=True,
                )
            print(f"    warm / cold ESS/s: {ess[True] / ess[False]:.2f}x", flush=True)


def bench_discrete() -> None:
    mdp, demos = problem(64, 3)
    space = rj.RewardSpace(W_VALUES, 3)
    prior = rj.priors.modified_uniform()
    kw = dict(beta=BETA, prior=prior, step_cost=STEP_COST)
    t0 = time.perf_counter()
    rj.discrete_posterior(mdp, demos, space, **kw)
    first = time.perf_counter() - t0
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        rj.discrete_posterior(mdp, demos, space, **kw)
        times.append(time.perf_counter() - t0)
    print(
        f"\ndiscrete posterior, 64x64, D=3, |W|^D = {space.size}: "
        f"{statistics.median(times):.3f} s after compilation (median of 3; first call "
        f"{first:.2f} s with compilation), {len(jax.devices())} device(s)"
    )


def _timed(fn, *args, repeats: int = 5):
    compiled = jax.jit(fn).lower(*args).compile()
    out = compiled(*args)
    jax.block_until_ready(out)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - t0)
    mem = compiled.memory_analysis()
    temp = getattr(mem, "temp_size_in_bytes", float("nan")) if mem is not None else float("nan")
    return statistics.median(times), temp, out


def _grad_case(H: int) -> dict:
    mdp, demos = problem(H, 3)
    arrays = demo_arrays(mdp, demos)
    w = jnp.asarray([-1.0, -0.5, 0.5], jnp.float32)
    iters = max(
        int(rj.soft_values(mdp, d.goal, np.asarray(w), beta=BETA, step_cost=STEP_COST).num_iters)
        for d in demos
    )
    K = int(np.ceil(iters / 10.0) * 10)

    def value_and_grad(st):
        def ll(wv):
            r = reward_map(mdp.dynamics.features, BETA * wv, STEP_COST)
            return jnp.sum(demo_log_likelihood(r, arrays, mdp.dynamics, st))

        return jax.value_and_grad(ll)

    t_a, m_a, (v_a, g_a) = _timed(value_and_grad(mdp.static(None)), w)
    t_u, m_u, (v_u, g_u) = _timed(value_and_grad(mdp.static(rj.SolverOptions(horizon=K))), w)
    return dict(
        K=K,
        adjoint_ms=1e3 * t_a,
        unrolled_ms=1e3 * t_u,
        adjoint_temp_mib=m_a / 2**20,
        unrolled_temp_mib=m_u / 2**20,
        max_grad_diff=float(jnp.max(jnp.abs(g_a - g_u))),
        ll_diff=float(abs(v_a - v_u)),
    )


def bench_grad(sizes=(64, 128)) -> dict:
    """custom_vjp (adjoint) vs jax.grad through a fixed K-sweep loop."""
    print("\ngradient of the log-likelihood, D=3, 4 demonstrations, 2 goals, float32")
    print(
        f"{'map':>8} {'K':>5} {'adjoint ms':>11} {'unrolled ms':>12} {'adjoint MiB':>12} "
        f"{'unrolled MiB':>13} {'max |grad diff|':>16}"
    )
    out = {}
    for H in sizes:
        r = _grad_case(H)
        print(
            f"{H}x{H:<5} {r['K']:>5} {r['adjoint_ms']:>11.1f} {r['unrolled_ms']:>12.1f} "
            f"{r['adjoint_temp_mib']:>12.2f} {r['unrolled_temp_mib']:>13.2f} "
            f"{r['max_grad_diff']:>16.2e}",
            flush=True,
        )
        out[f"{H}x{H}"] = r
    return out


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="fewer samples (a smoke run)")
    p.add_argument("--grad", action="store_true", help="also the gradient comparison")
    p.add_argument("--grad-only", action="store_true", help="only the gradient comparison")
    p.add_argument("--sampler", choices=mcmc.SAMPLERS, action="append", help="samplers")
    args = p.parse_args(argv)
    print("machine:", machine())
    if not args.grad_only:
        bench_mcmc(args.quick, tuple(args.sampler or ("nuts", "mala")))
        bench_discrete()
    if args.grad or args.grad_only:
        bench_grad()


if __name__ == "__main__":
    main()
