"""Benchmark of the exact discrete posterior.

Cases: (a) 64x64, 8-connected, D=3, W={-2,-1,0,1} (64 vectors), 3 demonstrations with
distinct goals; (b) the same map with D=6 (4096 vectors); (c) 128x128 with D=3; (maze) a 41x41
serpentine maze (walls on every odd row with one gap, alternating sides) with D=3 random
terrain and the full serpentine as the demonstration (802 steps). Every case runs the first
solver of the engine (a copy in ``benchmarks/_legacy_solver.py``, "old") and the library's in
the same process: wall time of the posterior, sweeps (max-plus and soft apart) and the ratio.
For each: wall time (after compilation), value-iteration sweeps, cell-action updates per
second, peak memory (each case runs in its own subprocess), the same posterior by a plain
numpy value iteration looping over weight vectors (timed on a subset and scaled when the space
is large), and the ratio; and the batched forward pass (expected feature counts) counted the
same way.

A cell-action update is one action of one cell in one sweep for one weight vector and one goal:
``vectors x goals x cells x actions x sweeps`` (sweeps summed over the solves, as each solve
reports them; they include the cheap max-plus start sweeps of the scaled solver).

    python benchmarks/bench_posterior.py            # all cases
    python benchmarks/bench_posterior.py --quick    # smaller numpy subsets
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

import numpy as np
from _machine import machine  # the script's own folder

CASES = {"a": (64, 3), "b": (64, 6), "c": (128, 3), "maze": (41, 3)}


def make_problem(size: int, D: int, seed: int = 0, maze: bool = False):
    from rabrl_jax.engine.demonstrations import line_cells

    if maze:
        rng = np.random.default_rng(seed)
        from rabrl_jax.scenarios.mazes import serpentine

        pas, cells = serpentine(size, size)
        return np.eye(D)[rng.integers(0, D, (size, size))], pas, [cells]

    rng = np.random.default_rng(seed)
    lab = rng.integers(0, D, (size, size))
    phi = np.eye(D)[lab]
    pas = rng.random((size, size)) > 0.1
    s = size - 1
    ends = [((2, 2), (s - 3, s - 10)), ((s - 2, 1), (1, s - 2)), ((s // 2, s // 2), (5, s - 5))]
    demos = []
    for a, b in ends:
        path = line_cells(a, b)
        pas[tuple(np.array(path).T)] = True
        demos.append(np.array(path))
    return phi, pas, demos


# ---- the numpy baseline: vectorised over cells, a Python loop over weight vectors -----------

MOVES_8 = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))


def numpy_values(r, pas, goal, tol=1e-6, max_iters=5000):
    H, W = r.shape
    V = np.full((H, W), -np.inf)
    V[goal] = 0.0
    free = pas.copy()
    free[goal] = False
    for _ in range(max_iters):
        P = np.full((H + 2, W + 2), -np.inf)
        P[1:-1, 1:-1] = V
        nb = np.stack([P[1 + dr : 1 + dr + H, 1 + dc : 1 + dc + W] for dr, dc in MOVES_8])
        m = nb.max(0)
        ms = np.where(np.isfinite(m), m, 0.0)
        with np.errstate(divide="ignore"):
            new = np.where(free, r + ms + np.log(np.exp(nb - ms).sum(0)), V)
        fin = np.isfinite(new)
        same = np.array_equal(fin, np.isfinite(V))
        if same and np.max(np.abs(new[fin] - V[fin]) / np.maximum(1, np.abs(new[fin]))) < tol:
            return new
        V = new
    return V


def numpy_log_likelihood(phi, pas, demos, w, beta, c):
    r = beta * phi @ w - c
    total = 0.0
    for d in demos:
        V = numpy_values(r, pas, tuple(d[-1]))
        total += r[d[:-1, 0], d[:-1, 1]].sum() - V[tuple(d[0])]
    return total


# ---- one case, in its own process ----------------------------------------------------------


def solver_sweeps(mdp, arrays, thetas, c, st):
    """Soft sweeps summed over the (vector, goal) solves of the library's solver."""
    import jax
    import jax.numpy as jnp

    from rabrl_jax.engine import mdp as M

    dyn = mdp.dynamics

    @jax.jit
    def count(th):
        def one(t):
            r = M.reward_map(dyn.features, t, c)
            masks = M.goal_masks(arrays.goals, r.shape)
            res = jax.vmap(lambda m: M.soft_value_iteration(r, m, dyn, st))(masks)
            return res.num_iters

        return jax.vmap(one)(th)

    return int(jax.device_get(count(jnp.asarray(thetas, mdp.dtype))).sum())


def time_posterior(fn, mdp, demos, space, kw, repeats=3):
    """``(first call s, best wall s, best CPU s of this process, posterior)`` over ``repeats``
    calls of ``fn`` after the first (CPU time is steadier than wall time on a shared machine)."""
    t0 = time.perf_counter()
    post = fn(mdp, demos, space, **kw)
    first = time.perf_counter() - t0
    best, cpu = float("inf"), float("inf")
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        post = fn(mdp, demos, space, **kw)
        best = min(best, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return first, best, cpu, post


def time_legacy_batch(mdp, arrays, thetas, c, max_iters, repeats, sub_batch):
    """Best wall time of the old solver's batched solve with ``sub_batch`` vectors per
    sub-batch (``None``: the library's automatic size)."""
    import _legacy_solver as legacy

    from rabrl_jax.engine import budget
    from rabrl_jax.engine import devices as devices_

    st = legacy.legacy_spec(mdp, max_iters)
    devs = devices_.resolve_devices(None)
    G = int(arrays.goals.shape[0])
    chunk = budget.chunk_size_for(mdp, G, budget.DEFAULT_MEMORY_BUDGET, len(devs))
    if sub_batch is None:
        sub_batch = budget.sub_batch_for(mdp, mdp.static())  # the new solver's size
    kw = dict(chunk=chunk, devices=devs, sub_batch=sub_batch)
    legacy.solve_batch(mdp, arrays, thetas, c, st, **kw)
    best = float("inf")
    for _ in range(repeats + 1):
        t0 = time.perf_counter()
        legacy.solve_batch(mdp, arrays, thetas, c, st, **kw)
        best = min(best, time.perf_counter() - t0)
    return best


def time_old_and_new(mdp, demos, space, kw, repeats) -> dict:
    """``{"old"|"new": (first_s, wall_s, cpu_s, posterior)}``, best of two alternating runs
    (old, new, old, new) so that load changes hit both alike."""
    import _legacy_solver as legacy

    import rabrl_jax as rj

    runs = {}
    for label, fn in (("old", legacy.legacy_posterior), ("new", rj.discrete_posterior)) * 2:
        first, wall, cpu, post = time_posterior(fn, mdp, demos, space, kw, repeats)
        if label in runs:
            wall, cpu = min(wall, runs[label][1]), min(cpu, runs[label][2])
            first = runs[label][0]
        runs[label] = (first, wall, cpu, post)
    return runs


def time_forward_pass(mdp, demo_cells, thetas, c) -> tuple[float, int]:
    """Wall seconds of the batched forward pass (expected feature counts from each demo start
    for every vector in ``thetas``; the soft values solved beforehand, outside the timing) and
    the forward sweeps it ran in all."""
    import jax
    import jax.numpy as jnp

    from rabrl_jax.engine import mdp as M

    st = mdp.static()
    starts = jnp.asarray(np.array([d[0] for d in demo_cells]))
    goals = jnp.asarray(np.array([d[-1] for d in demo_cells]))
    dyn = mdp.dynamics

    @jax.jit
    def values(th):  # [G, n, H, W] soft values, solved once outside the timed forward pass
        def one(theta, goal):
            r = M.reward_map(dyn.features, theta, c)
            gm = M.goal_masks(goal[None], r.shape)[0]
            return M.soft_value_iteration(r, gm, dyn, st).values

        return jax.vmap(lambda g: jax.vmap(lambda t: one(t, g))(th))(goals)

    @jax.jit
    def fwd(th, vals):
        def one(theta, v, start, goal):
            r = M.reward_map(dyn.features, theta, c)
            gm = M.goal_masks(goal[None], r.shape)[0]
            lp = M.log_policy(v, r, dyn, st)
            init = jnp.zeros(r.shape, r.dtype).at[start[0], start[1]].set(1.0)
            d, _, steps = M.forward_visitation(lp, init, gm, dyn, st)
            return jnp.einsum("hw,hwd->d", d, dyn.features), steps

        per_goal = jax.vmap(lambda vg, s, g: jax.vmap(lambda t, v: one(t, v, s, g))(th, vg))
        return per_goal(vals, starts, goals)

    th = jnp.asarray(thetas, jnp.float32)
    vals = jax.block_until_ready(values(th))
    jax.block_until_ready(fwd(th, vals))
    t0 = time.perf_counter()
    _, steps = jax.block_until_ready(fwd(th, vals))
    return time.perf_counter() - t0, int(np.asarray(steps).sum())


def time_numpy_baseline(phi, pas, demo_cells, space, post, c, k) -> tuple[float, float]:
    """The plain-numpy log-likelihood on ``k`` vectors spread over the space: its wall time
    scaled to the whole space, and its largest absolute difference from ``post``."""
    idx = np.linspace(0, space.size - 1, k).astype(int)
    t0 = time.perf_counter()
    ll_np = [numpy_log_likelihood(phi, pas, demo_cells, space.weights[i], 0.3, c) for i in idx]
    np_wall = (time.perf_counter() - t0) * space.size / k
    return np_wall, float(np.max(np.abs(np.array(ll_np) - post.log_likelihood[idx])))


def legacy_attribution(mdp, arrays, thetas, c, repeats, old_post, n) -> dict:
    """Where the old solver's time goes: the old solver with the new sub-batched solve of a
    chunk, and with a cap high enough to converge (the maze), timed on the batched solve
    alone; and (spaces up to 4096 vectors) the sweeps each solver ran."""
    import _legacy_solver as legacy

    from rabrl_jax.engine.devices import resolve_devices

    out = dict(old_sub_wall=time_legacy_batch(mdp, arrays, thetas, c, None, repeats, None))
    out["old_conv_wall"] = (
        time_legacy_batch(mdp, arrays, thetas, c, 20000, repeats, 0)
        if int(old_post.diagnostics.nonconverged.sum())
        else None
    )
    out.update(old_hard=0, old_soft=0, sweeps=0)
    if n <= 4096:
        devs = resolve_devices(None)
        _, _, soft, hard = legacy.solve_batch(
            mdp, arrays, thetas, c, legacy.legacy_spec(mdp), chunk=4096, devices=devs
        )
        out.update(old_hard=int(hard.sum()), old_soft=int(soft.sum()))
        out["sweeps"] = solver_sweeps(mdp, arrays, thetas, c, mdp.static())
    return out


def run_case(name: str, numpy_subset: int) -> dict:
    import jax

    import rabrl_jax as rj
    from rabrl_jax.engine import mdp as M

    size, D = CASES[name]
    phi, pas, demo_cells = make_problem(size, D, maze=name == "maze")
    mdp = rj.GridMDP(phi, pas)
    demos = [rj.Demonstration(d) for d in demo_cells]
    space = rj.RewardSpace([-2, -1, 0, 1], D)
    prior = rj.priors.modified_uniform()
    G = len(demos)
    A = mdp.num_actions
    cells = size * size
    arrays = M.demo_arrays(mdp, demos)
    thetas = 0.3 * space.weights
    repeats = 2 if space.size <= 1024 else 1
    runs = time_old_and_new(mdp, demos, space, dict(beta=0.3, prior=prior), repeats)
    (_, old_wall, old_cpu, old_post), (first, wall, cpu, post) = runs["old"], runs["new"]
    c = post.step_cost
    attr = legacy_attribution(mdp, arrays, thetas, c, repeats, old_post, space.size)
    sweeps = attr["sweeps"]
    updates = sweeps * cells * A
    max_rel_old_new = float(
        np.max(
            np.abs(post.log_likelihood - old_post.log_likelihood)
            / np.maximum(1.0, np.abs(post.log_likelihood))
        )
    )

    nf = min(space.size, 512)
    fwd_wall, fwd_steps = time_forward_pass(mdp, demo_cells, thetas[:nf], c)
    fwd_updates = fwd_steps * cells * A

    # numpy baseline on a subset of vectors, scaled to the whole space
    k = min(space.size, numpy_subset)
    np_wall, err = time_numpy_baseline(phi, pas, demo_cells, space, post, c, k)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # MiB (Linux: KiB)
    return dict(
        case=name,
        map=f"{size}x{size}",
        D=D,
        vectors=space.size,
        goals=G,
        compile_and_run_s=round(first, 3),
        old_wall_s=round(old_wall, 3),
        wall_s=round(wall, 3),
        old_over_new=round(old_wall / wall, 2),
        old_sub_batched_s=round(attr["old_sub_wall"], 3),
        old_converged_s=None if attr["old_conv_wall"] is None else round(attr["old_conv_wall"], 3),
        old_cpu_s=round(old_cpu, 3),
        cpu_s=round(cpu, 3),
        old_over_new_cpu=round(old_cpu / cpu, 2),
        old_max_plus_sweeps=attr["old_hard"],
        old_soft_sweeps=attr["old_soft"],
        sweeps=sweeps,
        old_nonconverged=int(old_post.diagnostics.nonconverged.sum()),
        nonconverged=int(post.diagnostics.nonconverged.sum()),
        max_rel_ll_old_vs_new=max_rel_old_new,
        updates=updates,
        gups=round(updates / wall / 1e9, 3),
        forward_vectors=nf,
        forward_wall_s=round(fwd_wall, 3),
        forward_gups=round(fwd_updates / fwd_wall / 1e9, 3),
        numpy_s=round(np_wall, 2),
        numpy_subset=k,
        speedup=round(np_wall / wall, 1),
        max_abs_ll_diff=err,
        peak_mib=round(peak),
        devices=len(jax.devices()),
    )


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--case", choices=sorted(CASES), action="append")
    p.add_argument("--quick", action="store_true", help="smaller numpy subsets")
    p.add_argument("--devices", type=int, default=0, help="host devices (0: one per core)")
    p.add_argument("--child", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        import rabrl_jax as rj

        rj.use_host_devices(args.devices or None)
        subset = 4 if args.quick else 16
        print(json.dumps(run_case(args.child, subset)))
        return 0
    import rabrl_jax as rj

    rj.use_host_devices(args.devices or None)
    print("machine:", machine())
    rows = []
    print("load average:", " ".join(f"{x:.1f}" for x in os.getloadavg()))
    for name in args.case or sorted(CASES):
        cmd = [sys.executable, __file__, "--child", name, "--devices", str(args.devices)]
        if args.quick:
            cmd.append("--quick")
        out = subprocess.run(cmd, capture_output=True, text=True)
        if out.returncode != 0:
            print(out.stderr, file=sys.stderr)
            return 1
        row = json.loads(out.stdout.strip().splitlines()[-1])
        rows.append(row)
        print(json.dumps(row))
    print()
    print("old solver (benchmarks/_legacy_solver.py) vs the library's, same process, best of runs:")
    print(
        "| case | map | D | vectors | old s | new s | old/new | old CPU s | new CPU s | "
        "old/new CPU | old sweeps (max-plus + soft) | new sweeps | unconverged old/new | "
        "max rel LL diff | old solver sub-batched s | old solver, cap 20000 s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['case']} | {r['map']} | {r['D']} | {r['vectors']} | {r['old_wall_s']} | "
            f"{r['wall_s']} | {r['old_over_new']}x | {r['old_cpu_s']} | {r['cpu_s']} | "
            f"{r['old_over_new_cpu']}x | {r['old_max_plus_sweeps']} + "
            f"{r['old_soft_sweeps']} | {r['sweeps']} | {r['old_nonconverged']}/"
            f"{r['nonconverged']} | {r['max_rel_ll_old_vs_new']:.1e} | {r['old_sub_batched_s']} | "
            f"{r['old_converged_s'] if r['old_converged_s'] is not None else '-'} |"
        )
    print()
    print(
        "| case | map | D | vectors | wall s | sweeps | G updates/s | fwd G updates/s | "
        "numpy s | speedup | peak MiB |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['case']} | {r['map']} | {r['D']} | {r['vectors']} | {r['wall_s']} | "
            f"{r['sweeps']} | {r['gups']} | {r['forward_gups']} | {r['numpy_s']} "
            f"(from {r['numpy_subset']}) | {r['speedup']}x | {r['peak_mib']} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
