"""Benchmark of :func:`rabrl_jax.sweep`: a 64x64 map, D=6, W={-2,-1,0,1} (4096 weight vectors),
8 betas (32768 solves), on 1 and on 2 host devices, in the same run.

    python benchmarks/bench_sweep.py            # the full benchmark
    python benchmarks/bench_sweep.py --quick    # 32x32, D=4, 4 betas (1024 solves)
    python benchmarks/bench_sweep.py --devices 1,2,4 --json out.json

Each device count runs in its own subprocess (JAX fixes the number of host devices when its
backend starts). Reported per device count: wall time of the whole sweep (compilation
included), the steady-state time after the first chunk, cell-action updates per second
(``rows x goals x cells x actions x sweeps``, counting the sweeps each solve needed), the CPU
time / wall time ratio (how many cores were busy), and the speedup over the first device
count. Timings on a shared machine are noisy: the load average is printed with them.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time

from _machine import cpu_model, usable_cpus  # the script's own folder


def machine_info() -> dict:
    info = {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
    }
    info["cpus_usable"] = usable_cpus()
    info["cpu"] = cpu_model()
    try:
        import jax
        import jaxlib

        info["jax"] = jax.__version__
        info["jaxlib"] = jaxlib.__version__
    except ImportError:  # pragma: no cover
        pass
    info["XLA_FLAGS"] = os.environ.get("XLA_FLAGS", "")
    return info


def problem(quick: bool, seed: int = 0):
    """A terrain map of random rectangular patches, with 3 demonstrations to one goal."""
    import numpy as np

    import rabrl_jax

    H = W = 32 if quick else 64
    D = 4 if quick else 6
    rng = np.random.default_rng(seed)
    labels = np.zeros((H, W), np.int64)
    for _ in range(H * W // 40):
        r, c = rng.integers(0, H), rng.integers(0, W)
        h, w = rng.integers(2, 9, size=2)
        labels[r : r + h, c : c + w] = rng.integers(0, D)
    passable = rng.random((H, W)) > 0.04
    goal = (H - 3, W - 3)
    starts = [(2, 2), (2, W // 2), (H // 2, 2)]
    passable[goal] = True
    demos = []
    from rabrl_jax.engine.demonstrations import line_cells

    for s in starts:
        cells = line_cells(s, goal, 8)
        for r, c in cells:
            passable[r, c] = True
        demos.append(rabrl_jax.Demonstration(cells))
    mdp = rabrl_jax.GridMDP(np.eye(D)[labels], passable)
    space = rabrl_jax.RewardSpace([-2.0, -1.0, 0.0, 1.0], D)
    betas = np.linspace(0.1, 1.0, 4 if quick else 8)
    return mdp, demos, space, betas


class _Clock:
    """A tqdm-like progress sink that records when each chunk finished."""

    def __init__(self):
        self.times: list[tuple[float, int]] = []

    def update(self, n):
        self.times.append((time.perf_counter(), int(n)))


def child(args) -> None:
    import jax

    # before importing rabrl_jax: importing it may start the backend (blackjax does)
    jax.config.update("jax_num_cpu_devices", args.child_devices)
    from rabrl_jax.engine import priors
    from rabrl_jax.engine.sweep import sweep

    if len(jax.local_devices()) < args.child_devices:
        raise SystemExit(f"asked for {args.child_devices} host devices, got {jax.local_devices()}")
    t_build = time.perf_counter()
    mdp, demos, space, betas = problem(args.quick)
    build = time.perf_counter() - t_build
    clock = _Clock()
    t0 = time.perf_counter()
    res = sweep(
        mdp,
        demos,
        space,
        betas=betas,
        epsilons=[0.0, 0.1, 0.2, 0.3, 0.4, 0.5],
        prior=priors.modified_uniform(),
        devices=args.child_devices,
        memory_budget=int(args.memory_budget * 2**20),
        progress=clock,
        store=args.child_store,
        processes=tuple(int(v) for v in args.child_process.split("/"))
        if args.child_process
        else None,
    )
    wall = time.perf_counter() - t0
    H, W = mdp.shape
    it = res.posterior.diagnostics.max_iters_used
    steady = None
    rows_steady = 0
    events = [(t, n) for t, n in clock.times if n > 0]  # one per finished chunk
    if len(events) >= 2:
        steady = events[-1][0] - events[0][0]
        rows_steady = sum(n for _, n in events[1:])
    updates = res.stats.cell_action_updates
    out = {
        "devices": len(jax.local_devices()),
        "map": f"{H}x{W}",
        "D": space.num_features,
        "vectors": space.size,
        "betas": len(betas),
        "rows": res.stats.estimate.num_rows,
        "goals": res.stats.estimate.num_goals,
        "chunk": res.stats.chunk,
        "chunks": res.stats.num_chunks,
        "max_sweeps": int(it),
        "build_s": build,
        "wall_s": wall,
        "solve_s": res.stats.solve_seconds,
        "steady_s": steady,
        "steady_rows": rows_steady,
        "cell_action_updates": updates,
        "updates_per_s": updates / wall,
        "executed_updates": res.stats.executed_updates,
        "useful_fraction": updates / res.stats.executed_updates,
        "steady_updates_per_s": (
            updates * rows_steady / res.stats.estimate.num_rows / steady if steady else None
        ),
        "estimate_s": res.stats.estimate.seconds,
    }
    print("RESULT " + json.dumps(out), flush=True)


def run_processes(args, env_flags=None) -> dict | None:
    """``args.processes`` concurrent 1-device children sharing one chunk store."""
    import tempfile

    n = args.processes
    env = dict(os.environ, JAX_NUM_CPU_DEVICES="1")
    if env_flags is not None:
        env["XLA_FLAGS"] = env_flags
    with tempfile.TemporaryDirectory(prefix="bench_sweep_store_") as store:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        procs = []
        for i in range(n):
            cmd = [sys.executable, os.path.abspath(__file__), "--child-devices", "1"]
            cmd += ["--child-process", f"{i}/{n}", "--child-store", store]
            cmd += ["--memory-budget", str(args.memory_budget)]
            cmd += ["--quick"] if args.quick else []
            procs.append(
                subprocess.Popen(
                    cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
                )
            )
        outs = [p.communicate() for p in procs]
        elapsed = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if any(p.returncode != 0 for p in procs):
        for (_, err), p in zip(outs, procs, strict=True):
            if p.returncode != 0:
                print(err[-3000:], file=sys.stderr)
        return None
    rs = [
        json.loads([ln for ln in o.splitlines() if ln.startswith("RESULT ")][-1][7:])
        for o, _ in outs
    ]
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {
        "processes": n,
        "devices": 1,
        "process_s": elapsed,
        "cpu_per_wall": cpu / elapsed,
        "wall_s": max(r["wall_s"] for r in rs),
        "cell_action_updates": sum(r["cell_action_updates"] for r in rs),
        "children": rs,
    }


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="32x32, D=4, 4 betas")
    ap.add_argument("--devices", default="1,2", help="host device counts to compare")
    ap.add_argument(
        "--memory-budget",
        type=float,
        default=None,
        help="MiB per device (default 256, --quick 16: several chunks per sweep)",
    )
    ap.add_argument("--json", default=None, help="also write the results here")
    ap.add_argument(
        "--xla-flags",
        default=None,
        help="XLA_FLAGS for the children, e.g. '--xla_cpu_multi_thread_eigen=false "
        "intra_op_parallelism_threads=1' (one thread per host device)",
    )
    ap.add_argument(
        "--processes",
        type=int,
        default=0,
        help="also run N concurrent 1-device processes sharing a chunk store (0: off)",
    )
    ap.add_argument("--child-devices", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--child-process", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--child-store", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.memory_budget is None:
        args.memory_budget = 16.0 if args.quick else 256.0
    return args


def run_device_count(args, n: int) -> dict | None:
    """One child process with ``n`` host devices; its result row, or None when it failed."""
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    cmd = [sys.executable, os.path.abspath(__file__), "--child-devices", str(n)]
    cmd += ["--memory-budget", str(args.memory_budget)] + (["--quick"] if args.quick else [])
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    env = dict(os.environ, JAX_NUM_CPU_DEVICES=str(n))
    if args.xla_flags is not None:
        env["XLA_FLAGS"] = args.xla_flags
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    elapsed = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        print(proc.stderr[-3000:], file=sys.stderr)
        return None
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")][-1]
    r = json.loads(line[len("RESULT ") :])
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    r["process_s"] = elapsed
    r["cpu_per_wall"] = cpu / elapsed
    r["load_before"] = load
    steady = r["steady_updates_per_s"]
    print(
        f"devices={r['devices']}: {r['map']} D={r['D']} {r['vectors']} vectors x "
        f"{r['betas']} betas = {r['rows']} solves x {r['goals']} goal(s), "
        f"{r['chunks']} chunk(s) of {r['chunk']}, max {r['max_sweeps']} sweeps | "
        f"wall {r['wall_s']:.1f} s (estimate {r['estimate_s']:.0f} s), "
        f"{r['updates_per_s'] / 1e6:.0f} M cell-action updates/s"
        + (f" ({steady / 1e6:.0f} M/s after the first chunk)" if steady else "")
        + f", {100 * r['useful_fraction']:.0f}% of executed updates useful"
        + f", cpu/wall {r['cpu_per_wall']:.2f}, load {load:.2f}",
        flush=True,
    )
    return r


def print_speedups(results: list[dict]) -> None:
    """Each device count's speedup over the first (wall, and after the first chunk)."""
    base = results[0]
    for r in results[1:]:
        s = base["wall_s"] / r["wall_s"]
        line = f"speedup {base['devices']} -> {r['devices']} devices: {s:.2f}x (wall)"
        if base["steady_s"] and r["steady_s"]:
            a = base["steady_updates_per_s"]
            b = r["steady_updates_per_s"]
            line += f", {b / a:.2f}x (after the first chunk)"
        r["speedup_wall"] = s
        print(line, flush=True)


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.child_devices is not None:
        child(args)
        return 0

    info = machine_info()
    if args.xla_flags is not None:
        info["XLA_FLAGS"] = args.xla_flags
    print("machine: " + ", ".join(f"{k}={v}" for k, v in info.items()), flush=True)
    results = []
    for n in [int(v) for v in args.devices.split(",")]:
        r = run_device_count(args, n)
        if r is None:
            return 1
        results.append(r)
    print_speedups(results)
    if args.processes > 0:
        r = run_processes(args, env_flags=args.xla_flags)
        if r is None:
            return 1
        results.append(r)
        one = next((x for x in results if x["devices"] == 1 and "processes" not in x), None)
        print(
            f"{args.processes} processes x 1 device sharing a store: wall {r['process_s']:.1f} s "
            f"(imports and compilation included), cpu/wall {r['cpu_per_wall']:.2f}"
            + (
                f"; speedup over 1 process: {one['process_s'] / r['process_s']:.2f}x" if one else ""
            ),
            flush=True,
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"machine": info, "quick": args.quick, "results": results}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
