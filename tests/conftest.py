"""Test configuration: two CPU devices (to exercise the sharded path) and 64-bit JAX enabled,
so that float32 and float64 variants can both be tested. Engine code always uses explicit
dtypes, so enabling x64 changes nothing for float32 inputs.

Compiled programs are kept in JAX's persistent compilation cache, in a folder of pytest's
cache (``.pytest_cache/d/rabrl_jax_xla``), so that a second run reads them back instead of
compiling again; the folder is exported as ``RABRL_JAX_CACHE`` so that the CLI and the
subprocesses the tests start use it too (never the user's own cache). ``RABRL_JAX_CACHE=off``
or ``-p no:cacheprovider`` (or deleting ``.pytest_cache``) gives a cold run.

XLA compiles the tests' programs for a short compile (:data:`FAST_COMPILE_FLAGS`, added to
``XLA_FLAGS`` for this process and the subprocesses it starts): without LLVM's optimisation
passes (``--xla_backend_optimization_level=0``) and with XLA:CPU's elemental emitters instead
of its fusion emitters (``--xla_cpu_use_fusion_emitters=false``), and each program's machine
code generated in one piece (``--xla_cpu_parallel_codegen_split_count=1``, not split into
modules compiled on several threads: the two workers already keep both cores busy). The suite
is compile-bound (thousands of small programs that run for milliseconds): the first flag cuts
the default suite's CPU time by about a quarter, the second about halves what the compiles
still cost, the third another 6-13 % of a compile-heavy file's CPU
(docs/benchmarks.md). XLA's HLO passes (fusion, simplification) still run, so the programs
compute the same thing; the elemental emitters may round a reduction differently in programs
of different shapes, so the few checks of bit-equality across shapes allow a few ulps in this
run (tests/exactness.py). The Jacobi solver's inner loops are not unrolled in this run
(:data:`TEST_UNROLL`): the same sweeps in the same order, in a smaller program.
``.ci/run`` sets ``RABRL_JAX_TEST_OPTIMIZED=1``, which keeps XLA's defaults and the solver's
unrolling: CI runs the whole suite, bit-equality included, on the programs users run."""

import csv
import gc
import os
import time

FAST_COMPILE_FLAGS = {
    "--xla_backend_optimization_level": "0",
    "--xla_cpu_use_fusion_emitters": "false",
    "--xla_cpu_parallel_codegen_split_count": "1",
}
"""XLA flags of the default test run (a flag the user set in ``XLA_FLAGS`` is kept)."""

OPTIMIZED = os.environ.get("RABRL_JAX_TEST_OPTIMIZED", "") in ("1", "true", "yes")
"""Whether this run compiles as users do (XLA's defaults, the solver's own unrolling)."""

if not OPTIMIZED:
    _flags = os.environ.get("XLA_FLAGS", "")
    for _flag, _value in FAST_COMPILE_FLAGS.items():
        if _flag not in _flags:
            _flags = f"{_flags} {_flag}={_value}".strip()
    os.environ["XLA_FLAGS"] = _flags

import pytest  # noqa: E402

TEST_UNROLL = 1
"""Sweeps per iteration of the Jacobi block's inner ``fori_loop`` in the default run
(``rabrl_jax.engine.mdp.linear.UNROLL``, 7 for users and in CI): unrolling changes neither
which sweeps run nor their order, only the size of the program XLA compiles; not unrolled,
test_posterior and test_solver_long_paths take 7 % less CPU (docs/benchmarks.md)."""


def _start_jax() -> None:
    """JAX's settings for the tests: two CPU devices, 64-bit types, :data:`TEST_UNROLL`."""
    import jax

    jax.config.update("jax_num_cpu_devices", 2)
    jax.config.update("jax_enable_x64", True)
    if not OPTIMIZED:
        from rabrl_jax.engine.mdp import linear

        linear.UNROLL = TEST_UNROLL


def _hands_out_only(config) -> bool:
    """Whether this process is pytest-xdist's controller: it hands the tests to its worker
    processes and reports, and runs, collects and imports nothing of JAX (about 1.6 CPU-s,
    before the workers start)."""
    return (
        "PYTEST_XDIST_WORKER" not in os.environ
        and config.getoption("dist", "no") != "no"
        and bool(config.getoption("tx", None))
        and not config.getoption("collectonly")
    )


CACHE_FOLDER = "rabrl_jax_xla"
"""Folder of the compilation cache inside pytest's cache."""


COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"
"""JAX's monitoring event for one XLA compilation (its duration in seconds)."""

STEP_EVENTS = {
    "/jax/core/compile/jaxpr_trace_duration": "trace",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
    "/jax/compilation_cache/cache_retrieval_time_sec": "cache_read",
}
"""JAX's monitoring events for the other steps before a program runs: tracing to a jaxpr,
lowering it to MLIR, reading a compiled program back from the persistent cache."""

_compiles: list[float] = []
_steps: dict[str, float] = {}


def pytest_addoption(parser):
    parser.addoption(
        "--compile-report",
        metavar="CSV",
        default=None,
        help="append one row per test (nodeid, XLA compilations, seconds compiling, wall "
        "seconds, CPU seconds of the test's process, seconds tracing, seconds lowering, "
        "programs read from the persistent cache, the xdist worker, its start as seconds "
        "since the epoch) to CSV: which tests cost the most and how the workers' loads "
        "compare (each xdist worker appends its own rows)",
    )


def _on_duration(event: str, seconds: float, **_) -> None:
    if event == COMPILE_EVENT:
        _compiles.append(seconds)
    elif event in STEP_EVENTS:
        step = STEP_EVENTS[event]
        _steps[step] = _steps.get(step, 0.0) + (1.0 if step == "cache_read" else seconds)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    _compiles.clear()  # set-up (module fixtures), call and teardown all count for this test
    _steps.clear()
    t0, c0, start = time.perf_counter(), time.process_time(), time.time()
    yield
    path = item.config.getoption("--compile-report")
    if path:
        row = [item.nodeid, len(_compiles), f"{sum(_compiles):.2f}"]
        row += [f"{time.perf_counter() - t0:.2f}", f"{time.process_time() - c0:.2f}"]
        row += [f"{_steps.get(k, 0.0):.2f}" for k in ("trace", "lower")]
        row.append(int(_steps.get("cache_read", 0)))
        row += [os.environ.get("PYTEST_XDIST_WORKER", "main"), f"{start:.2f}"]
        with open(path, "a", newline="") as f:
            csv.writer(f).writerow(row)


def pytest_configure(config):
    if _hands_out_only(config):
        return
    _start_jax()
    import jax

    from rabrl_jax.engine import compile_cache

    if config.getoption("--compile-report"):
        jax.monitoring.register_event_duration_secs_listener(_on_duration)

    if compile_cache.ENV not in os.environ:
        cache = getattr(config, "cache", None)
        if cache is None:  # -p no:cacheprovider: no folder of the run's own, so no cache
            os.environ[compile_cache.ENV] = "off"
        else:
            os.environ[compile_cache.ENV] = str(cache.mkdir(CACHE_FOLDER))
    compile_cache.enable_compilation_cache()


HEAVY_FIRST = (
    "test_posterior.py",  # the 6 x 6 group
    "test_mdp.py",
    "test_solver_long_paths.py",
    "test_mcmc.py",
    "test_pipeline.py",
    "test_buckets.py",
    "test_cli_interrupt.py",
    "test_baseline.py",
    "test_query_ranking.py",
    "test_cvar_planner.py",  # the risk maps
    "test_solver_warm.py",
    "test_cli_plan.py",  # the 7 x 10 scenario
    "test_precision.py",
    "test_sweep.py",
    "test_village.py",
    "test_examples.py",
    "test_bag_cases.py",
    "test_sweep_cli.py",
    "test_perception_pipeline.py",
    "test_mcmc_warm.py",
    "test_compile_cache.py",
)
"""Files, or groups of :data:`SAME_PROGRAMS`, that take the longest (8-95 wall seconds each in
a cold run, ``--compile-report``), run first, longest first; the many short files fill in at
the end. The two workers take whole files or groups (``--dist loadgroup``), so a long one
started last leaves the other worker idle: with only the eight longest first, test_precision,
test_solver_warm and test_sweep (18-20 s each) ran last on one worker, which ended 22 s after
the other."""

SAME_PROGRAMS = {
    "6x6": (
        "test_posterior.py",
        "test_posterior_update.py",
        "test_questions.py",
        "test_programs.py",
        "test_selection.py",
        "test_guards.py",
    ),
    "7x10": ("test_cli_ask.py", "test_cli_plan.py", "test_cli_trust.py"),
    "risk_maps": (
        "test_cvar_planner.py",
        "test_monitor.py",
        "test_path_risk.py",
        "test_risk_layers.py",
    ),
    "mcmc_result": ("test_mcmc.py", "test_support.py"),
}
"""Test files that compile the same programs, each group run by one worker (pytest-xdist's
``xdist_group``), which compiles them once: the 6 x 6 map of test_posterior (also in
test_posterior_update, test_questions' answer, test_programs and test_selection) with
village-small's fit (test_guards' ``rabrl fit``, test_questions' village), the 7 x 10 scenario
of tests/cli_checks.py (test_cli_ask, test_cli_plan, test_cli_trust), the maps of
tests/risk_maps.py and the 1 x 4 x 2 float64 samples whose R-hat / ESS program test_mcmc and
test_support both compile (blackjax's ``_rhat_ess``). Every other file is a group of its own."""

_GROUP_OF = {name: group for group, names in SAME_PROGRAMS.items() for name in names}


def _group(item) -> str:
    return _GROUP_OF.get(item.path.name, item.path.name)


def pytest_itemcollected(item):
    if item.config.pluginmanager.hasplugin("xdist"):  # its mark (unknown without it)
        item.add_marker(pytest.mark.xdist_group(_group(item)))


GC_THRESHOLDS = (10_000, 50, 1_000)
"""Python's cyclic garbage collector in the test processes (``gc.set_threshold``): its
default (700, 10, 10) spends about 5 % of a compile-heavy file's CPU time walking the objects
that tracing and lowering create; the collections run less often, and the objects alive at the
end of collection and of each test file are collected once and then frozen (``gc.freeze``),
so that later collections walk only what the following files create."""


def _collect_and_freeze() -> None:
    gc.collect()
    gc.freeze()


def pytest_collection_finish(session):
    gc.set_threshold(*GC_THRESHOLDS)
    _collect_and_freeze()


@pytest.hookimpl(trylast=True)  # after the file's fixtures are torn down
def pytest_runtest_teardown(item, nextitem):
    if nextitem is None or nextitem.path != item.path:  # the last test of a file
        _collect_and_freeze()


def pytest_collection_modifyitems(config, items):
    rank = {}
    for i, name in enumerate(HEAVY_FIRST):  # a group at the place of its heaviest file
        rank.setdefault(_GROUP_OF.get(name, name), i)
    first = {}  # each group's files together, at the place of its first file
    for item in items:
        first.setdefault(_group(item), len(first))
    items.sort(key=lambda item: (rank.get(_group(item), len(rank)), first[_group(item)]))
