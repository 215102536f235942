"""Test configuration: two CPU devices (to exercise the sharded path) and 64-bit JAX enabled,
so that float32 and float64 variants can both be tested. Engine code always uses explicit
dtypes, so enabling x64 changes nothing for float32 inputs.

Compiled programs are kept in JAX's persistent compilation cache, in a folder of pytest's
cache (``.pytest_cache/d/rabrl_jax_xla``), so that a second run reads them back instead of
compiling again; the folder is exported as ``RABRL_JAX_CACHE`` so that the CLI and the
subprocesses the tests start use it too (never the user's own cache). ``RABRL_JAX_CACHE=off``
or ``-p no:cacheprovider`` (or deleting ``.pytest_cache``) gives a cold run."""

import os

import jax

jax.config.update("jax_num_cpu_devices", 2)
jax.config.update("jax_enable_x64", True)

CACHE_FOLDER = "rabrl_jax_xla"
"""Folder of the compilation cache inside pytest's cache."""


def pytest_configure(config):
    from rabrl_jax.engine import compile_cache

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
