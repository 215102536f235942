"""Time to first answer: compile counts and seconds, old code against new, in one run.

Every measurement runs in a child process with ``PYTHONPATH`` pointing at one source tree:
"new" is this checkout, "old" a ``git worktree`` of ``--old`` (default ``4fb0e27``, made under
``/tmp`` when missing). Sections:

- ``cli``: a fresh process running ``rabrl fit village-small`` (and a bare ``import rabrl_jax``)
  with no cache, an empty persistent compilation cache and a warm one (the old tree through
  JAX's own cache, ``JAX_COMPILATION_CACHE_DIR``, which it did not turn on by itself);
- ``steps``: in one warm process (no persistent cache), the first posterior on a map, then a
  map of a new size, demonstrations of new lengths, one more demonstration, one more goal,
  shorter demonstrations (a new length bucket before demonstrations of up to 64 cells shared
  one), a new reward-space size, a map of a new size bucket, and the steady-state call on
  32x32 with 64 vectors and 3 goals;
- ``planner``: in one warm process, a planner's session on five maps of one size bucket (a
  posterior, its update, costmaps, plans, CVaR plans, the monitor, likelihoods, visitations,
  feature counts, soft values, simulated demonstrations, queries, maxent IRL): per map, the
  compilations and which calls compiled;
- ``loop``: an active-learning loop in one warm process (posterior, queries, the best query's
  simulated demonstration added), per iteration the compilations of the posterior and the
  queries;
- ``goals``: in warm processes (three per tree at least, alternating), a 32x32 posterior with
  one demonstration more to a new goal at each call (1 -> 4 goals) and the steady call on
  16x16-64x64 maps with 1, 3 and 4 goals;
- ``queries``: in one warm process, ``suggest_demonstrations`` on supports that shrink (as an
  active-learning loop's do) and on maps of two new sizes in a bucket;
- ``blocks`` (new tree only): compile seconds and steady-state time of that 32x32 posterior
  against the Jacobi solver's block size and unrolling;
- ``sub-batches`` (new tree only): the batched solve of 64 vectors on 16x16 to 64x64 maps
  against the sub-batch size (the old 1 MiB rule and the solver's rule marked);
- ``options`` (new tree only): compile and solve time of the 32x32 batched solve's program
  under the XLA options the library sets on CPU (:func:`rabrl_jax.engine.mdp.compiler_options`),
  one at a time, and whether the results stay bit-identical;
- ``settings`` (new tree only): the batched solve on 16x16-48x48 maps with the old settings (1
  MiB sub-batches, no XLA options) and the library's, interleaved in one process;
- ``devices`` (new tree only): the posterior on 16x16-64x64 maps with one CPU device and with
  two (``use_host_devices(2)``), compile seconds, first call and steady state, in one process.

For each: wall seconds, the number of XLA compilations and the seconds spent in them (JAX's
monitoring events ``/jax/core/compile/backend_compile_duration``, less persistent-cache hits).

    python benchmarks/bench_latency.py                  # all sections
    python benchmarks/bench_latency.py --section steps --repeat 2
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _latency_sections import (  # the script's own folder
    Counter,
    child_block,
    child_devices,
    child_goals,
    child_loop,
    child_options,
    child_planner,
    child_queries,
    child_settings,
    child_sub_batches,
    posterior_call,
)
from _machine import machine  # the script's own folder

STEPS = [
    ("first call: 30x30, 2 demos (30, 20 cells), 2 goals, 64 vectors", 30, (30, 20), 2, 4),
    ("new map size: 31x31", 31, (30, 20), 2, 4),
    ("new demo lengths: 25, 17 cells", 31, (25, 17), 2, 4),
    ("one more demo (3 demos, 2 goals)", 31, (25, 17, 22), 2, 4),
    ("one more goal (3 demos, 3 goals)", 31, (25, 17, 22), 3, 4),
    ("shorter demos, a new length bucket: 12, 9, 10 cells", 31, (12, 9, 10), 3, 4),
    ("new reward-space size: 27 vectors", 31, (25, 17, 22), 3, 3),
    ("new size bucket: 40x40", 40, (25, 17, 22), 3, 3),
    ("32x32, 64 vectors, 3 goals: first", 32, (25, 17, 22), 3, 4),
]


def child_steps(repeat: int) -> list[dict]:
    import warnings

    warnings.simplefilter("ignore")
    t0 = time.perf_counter()
    counter = Counter()
    import rabrl_jax as rj

    rows = [dict(step="import rabrl_jax", wall_s=round(time.perf_counter() - t0, 3))]
    for name, size, lengths, goals, nvals in STEPS:
        values = [-2, -1, 0, 1][:nvals] if nvals == 4 else [-1, 0, 1]
        call = posterior_call(rj, size, lengths, goals, values)
        snap = counter.snapshot()
        t = time.perf_counter()
        call()
        rows.append(
            dict(step=name, wall_s=round(time.perf_counter() - t, 3), **counter.since(snap))
        )
    snap = counter.snapshot()
    best = float("inf")
    for _ in range(max(5, repeat)):
        t = time.perf_counter()
        call()
        best = min(best, time.perf_counter() - t)
    rows.append(
        dict(step="32x32, 64 vectors, 3 goals: steady (best)", wall_s=round(best, 4))
        | counter.since(snap)
    )
    return rows


def child_cli(out: str) -> dict:
    counter = Counter()
    from rabrl_jax.cli import main

    rc = main(["fit", "village-small", "--out", out, "--no-progress"])
    return dict(rc=rc, **counter.since((0, 0.0, 0)))


HERE = Path(__file__).resolve().parent
NEW = HERE.parent
COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"
HIT_EVENT = "/jax/compilation_cache/cache_hits"


# ---- in the child ------------------------------------------------------------------------------


# ---- in the parent -----------------------------------------------------------------------------


def old_tree(ref: str) -> Path:
    path = Path(tempfile.gettempdir()) / f"rabrl-old-{ref}"
    if ref == "4fb0e27" and (Path(tempfile.gettempdir()) / "rabrl-old" / "rabrl_jax").is_dir():
        path = Path(tempfile.gettempdir()) / "rabrl-old"
    if not (path / "rabrl_jax").is_dir():
        subprocess.run(
            ["git", "-C", str(NEW), "worktree", "add", "--detach", str(path), ref],
            check=True,
            capture_output=True,
        )
    return path


def run_child(tree: Path, args: list[str], env_extra: dict | None = None, timeout=1800):
    """``(wall s of the whole process, parsed JSON of its last line)``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_COMPILATION_CACHE")}
    env.update(PYTHONPATH=str(tree), RABRL_JAX_CACHE="off")
    env.update(env_extra or {})
    cmd = [sys.executable, str(HERE / "bench_latency.py"), *args]
    t = time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout, cwd="/tmp")
    wall = time.perf_counter() - t
    if out.returncode != 0:
        raise RuntimeError(f"{tree} {args}: {out.stderr[-2000:]}")
    return wall, json.loads(out.stdout.strip().splitlines()[-1])


def cache_env(label: str, folder: Path) -> dict:
    if label == "new":
        return {"RABRL_JAX_CACHE": str(folder)}
    return {
        "JAX_COMPILATION_CACHE_DIR": str(folder),
        "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
    }


def section_cli(trees: dict, repeat: int) -> list[dict]:
    rows = []
    for _ in range(repeat):
        for label, tree in trees.items():
            env = {k: v for k, v in os.environ.items()}
            env.update(PYTHONPATH=str(tree))
            t = time.perf_counter()
            subprocess.run(
                [sys.executable, "-c", "import rabrl_jax"], check=True, env=env, cwd="/tmp"
            )
            rows.append(
                dict(tree=label, run="bare import", wall_s=round(time.perf_counter() - t, 2))
            )
            folder = Path(tempfile.mkdtemp(prefix=f"bench-latency-cache-{label}-"))
            out = tempfile.mkdtemp(prefix="bench-latency-fit-")
            runs = [("no cache", {}), ("empty cache", cache_env(label, folder))]
            runs.append(("warm cache", cache_env(label, folder)))
            for run, extra in runs:
                wall, res = run_child(tree, ["--child-cli", out], extra)
                rows.append(dict(tree=label, run=run, wall_s=round(wall, 2), **res))
            shutil.rmtree(folder, ignore_errors=True)
            shutil.rmtree(out, ignore_errors=True)
    return rows


def table(rows: list[dict], cols: list[str]) -> str:
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append("| " + " | ".join(str(r.get(c, "")) for c in cols) + " |")
    return "\n".join(lines)


CHILD_TABLES = {
    "sub-batches": (
        "--child-sub-batches",
        "sub-batch size (new tree; 64 vectors, 3 goals, 1 device, best of 5)",
        ["map", "sub_batch", "ms", "needed_G_per_s", "ran_G_per_s", "ran_over_needed"],
    ),
    "options": (
        "--child-options",
        "XLA options of the batched solve (new tree; 32x32, 64 vectors, 3 goals)",
        ["options", "compile_s", "compile_cpu_s", "solve_ms", "identical", "max_abs_dll"],
    ),
    "devices": (
        "--child-devices",
        "one CPU device vs two (new tree; posterior, 64 vectors, 3 goals, best of 10)",
        ["map", "devices", "compiles", "compile_s", "first_s", "best_ms", "median_ms", "identical"],
    ),
    "settings": (
        "--child-settings",
        "old vs new settings of the batched solve (new tree; 64 vectors, 3 goals)",
        ["map", "settings", "sub_batch", "best_ms", "median_ms", "max_abs_dll"],
    ),
}
"""Sections that print one table from a child process of the new tree: (the child's flag, the
table's title, its columns)."""


PLAIN_CHILDREN = {
    "--child-sub-batches": child_sub_batches,
    "--child-options": child_options,
    "--child-settings": child_settings,
    "--child-devices": child_devices,
    "--child-queries": child_queries,
    "--child-planner": child_planner,
    "--child-loop": child_loop,
    "--child-goals": child_goals,
}
"""Child flags without arguments and the functions whose rows they print (as JSON)."""

SECTIONS = ["cli", "steps", "planner", "queries", "loop", "goals", "blocks", *CHILD_TABLES]


def load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def old_new_rows(out: dict, key: str, extra: tuple = ()) -> list[dict]:
    """Rows pairing the old and the new tree's results of one child, call by call."""
    rows = []
    for old, new in zip(out["old"], out["new"], strict=True):
        row = {key: new[key], **{k: new[k] for k in extra}}
        row.update(old_s=old["wall_s"], old_compiles=old.get("compiles", ""))
        row.update(old_compile_s=old.get("compile_s", ""), new_s=new["wall_s"])
        row.update(new_compiles=new.get("compiles", ""), new_compile_s=new.get("compile_s", ""))
        rows.append(row)
    return rows


def section_steps(trees: dict, repeat: int) -> None:
    print("\nwarm process, no persistent cache (wall s of each call):")
    for _ in range(repeat):
        out = {k: run_child(t, ["--child-steps", "--repeat", "5"])[1] for k, t in trees.items()}
        cols = ["step", "old_s", "old_compiles", "old_compile_s", "new_s", "new_compiles"]
        print(table(old_new_rows(out, "step"), cols + ["new_compile_s"]))
        print("load:", load())


def section_planner(trees: dict) -> None:
    print("\na planner's session, warm process, no persistent cache (all calls on each map):")
    for label, tree in trees.items():
        rows = [dict(tree=label, **r) for r in run_child(tree, ["--child-planner"])[1]]
        print(table(rows, ["tree", "map", "wall_s", "compiles", "compile_s", "compiled"]))
    print("load:", load())


def section_queries(trees: dict) -> None:
    print("\nsuggest_demonstrations, warm process, no persistent cache (wall s of each call):")
    out = {label: run_child(tree, ["--child-queries"])[1] for label, tree in trees.items()}
    cols = ["call", "support", "old_s", "old_compiles", "new_s", "new_compiles", "new_compile_s"]
    print(table(old_new_rows(out, "call", ("support",)), cols))
    print("load:", load())


def section_loop(trees: dict) -> None:
    print("\nan active-learning loop, warm process, no persistent cache (wall s, compiles):")
    cols = ["tree", "iteration", "demos", "goals", "support", "post_s", "post_compiles"]
    cols += ["query_s", "query_compiles"]
    for label, tree in trees.items():
        rows = [dict(tree=label, **r) for r in run_child(tree, ["--child-loop"])[1]]
        print(table(rows, cols))
    print("load:", load())


def section_goals(trees: dict, repeat: int) -> None:
    print("\ngoal counts, warm process, no persistent cache (wall s; steady: best of 10 per")
    print(f"process, then the best of {max(repeat, 3)} processes per tree, the trees alternating):")
    runs = {label: [] for label in trees}
    for _ in range(max(repeat, 3)):
        for label, tree in trees.items():
            runs[label].append(run_child(tree, ["--child-goals"])[1])
    rows = []
    for k, first in enumerate(runs["new"][0]):
        row = dict(call=first["call"])
        for label in trees:
            got = [r[k] for r in runs[label]]
            row[f"{label}_s"] = min(r["wall_s"] for r in got)
            row[f"{label}_compiles"] = got[0].get("compiles", "")
        rows.append(row)
    print(table(rows, ["call", "old_s", "old_compiles", "new_s", "new_compiles"]))
    print("load:", load())


def section_blocks() -> None:
    rows = []
    for block, unroll in [(32, 7), (32, 1), (32, 2), (32, 4), (16, 2), (64, 2), (32, 14)]:
        rows.append(run_child(NEW, ["--child-block", str(block), str(unroll)])[1])
    print("\nJacobi block size / unrolling (new tree; 32x32, 64 vectors, 3 goals):")
    cols = ["block", "unroll", "compiles", "compile_s", "first_s", "steady_ms", "sweeps"]
    print(table(rows, cols))


def run_as_child(args) -> bool:
    """Run the child the arguments name, if any, printing its JSON; whether one ran."""
    if args.child_steps:
        print(json.dumps(child_steps(args.repeat)))
    elif args.child_block:
        print(json.dumps(child_block(*args.child_block)))
    elif args.child_cli:
        print(json.dumps(child_cli(args.child_cli)))
    else:
        flag = next((f for f in PLAIN_CHILDREN if getattr(args, f[2:].replace("-", "_"))), None)
        if flag is None:
            return False
        print(json.dumps(PLAIN_CHILDREN[flag]()))
    return True


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--old", default="4fb0e27", help="git ref of the old code (4fb0e27)")
    p.add_argument("--section", choices=SECTIONS, action="append")
    p.add_argument("--repeat", type=int, default=1, help="runs of each section (1)")
    p.add_argument("--child-steps", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--child-block", nargs=2, type=int, help=argparse.SUPPRESS)
    p.add_argument("--child-cli", help=argparse.SUPPRESS)
    for flag in PLAIN_CHILDREN:
        p.add_argument(flag, action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if run_as_child(args):
        return 0
    sections = args.section or SECTIONS
    trees = {"old": old_tree(args.old), "new": NEW}
    print("machine:", machine())
    print("old:", args.old, trees["old"], "| new:", NEW)
    if "cli" in sections:
        rows = section_cli(trees, args.repeat)
        print("\n`rabrl fit village-small`, fresh process (wall s of the whole process):")
        print(table(rows, ["tree", "run", "wall_s", "compiles", "compile_s", "cache_hits"]))
    if "steps" in sections:
        section_steps(trees, args.repeat)
    if "planner" in sections:
        section_planner(trees)
    if "queries" in sections:
        section_queries(trees)
    if "loop" in sections:
        section_loop(trees)
    if "goals" in sections:
        section_goals(trees, args.repeat)
    if "blocks" in sections:
        section_blocks()
    for name, (flag, title, cols) in CHILD_TABLES.items():
        if name in sections:
            print(f"\n{title}:")
            print(table(run_child(NEW, [flag])[1], cols))
            print("load:", load())
    print("\nload at the end:", load())
    return 0


if __name__ == "__main__":
    sys.exit(main())
