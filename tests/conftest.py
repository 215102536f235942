"""Test configuration: two CPU devices (to exercise the sharded path) and 64-bit JAX enabled,
so that float32 and float64 variants can both be tested. Engine code always uses explicit
dtypes, so enabling x64 changes nothing for float32 inputs.

Compiled programs are kept in JAX's persistent compilation cache, in a folder of pytest's
cache (``.pytest_cache/d/rabrl_jax_xla``), so that a second run reads them back instead of
compiling again; the folder is exported as ``RABRL_JAX_CACHE`` so that the CLI and the
subprocesses the tests start use it too (never the user's own cache). ``RABRL_JAX_CACHE=off``
or ``-p no:cacheprovider`` (or deleting ``.pytest_cache``) gives a cold run.

XLA compiles the tests' programs without LLVM's optimisation passes
(``--xla_backend_optimization_level=0``, added to ``XLA_FLAGS`` for this process and the
subprocesses it starts): the suite is compile-bound (thousands of small programs that run for
milliseconds), and this cuts the default suite's wall and CPU time by about a quarter
(556 -> 432 s, 1090 -> 838 CPU-s, cold; docs/benchmarks.md); XLA's own HLO passes
(fusion, simplification) still run, so the programs compute the same thing. ``.ci/run`` sets
``RABRL_JAX_TEST_OPTIMIZED=1``, which keeps XLA's default level: CI runs the whole suite on the
programs users run."""

import csv
import os
import time

OPT_FLAG = "--xla_backend_optimization_level"
if os.environ.get("RABRL_JAX_TEST_OPTIMIZED", "") not in ("1", "true", "yes"):
    _flags = os.environ.get("XLA_FLAGS", "")
    if OPT_FLAG not in _flags:  # a level the user chose is kept
        os.environ["XLA_FLAGS"] = f"{_flags} {OPT_FLAG}=0".strip()

import jax  # noqa: E402 - after XLA_FLAGS
import pytest  # noqa: E402

jax.config.update("jax_num_cpu_devices", 2)
jax.config.update("jax_enable_x64", True)

CACHE_FOLDER = "rabrl_jax_xla"
"""Folder of the compilation cache inside pytest's cache."""


COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"
"""JAX's monitoring event for one XLA compilation (its duration in seconds)."""

_compiles: list[float] = []


def pytest_addoption(parser):
    parser.addoption(
        "--compile-report",
        metavar="CSV",
        default=None,
        help="append one row per test (nodeid, XLA compilations, seconds compiling, wall "
        "seconds, CPU seconds of the test's process) to CSV: which tests cost the most (each "
        "xdist worker appends its own rows)",
    )


def _on_duration(event: str, seconds: float, **_) -> None:
    if event == COMPILE_EVENT:
        _compiles.append(seconds)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    _compiles.clear()  # set-up (module fixtures), call and teardown all count for this test
    t0, c0 = time.perf_counter(), time.process_time()
    yield
    path = item.config.getoption("--compile-report")
    if path:
        row = [item.nodeid, len(_compiles), f"{sum(_compiles):.2f}"]
        row += [f"{time.perf_counter() - t0:.2f}", f"{time.process_time() - c0:.2f}"]
        with open(path, "a", newline="") as f:
            csv.writer(f).writerow(row)


def pytest_configure(config):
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
    "test_mcmc_warm.py",
    "test_solver_long_paths.py",
    "test_mcmc.py",
    "test_mdp.py",
    "test_posterior.py",
    "test_sweep.py",
)
"""Files that compile the most (tens of CPU seconds each), run first: the two workers take
whole files (``--dist loadfile``), so a heavy file started last would leave one worker idle
at the end."""


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(HEAVY_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: order kept
