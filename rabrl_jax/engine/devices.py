"""Devices: use every CPU core (host devices) or accelerator for the batched reward axis.

XLA on CPU runs one batched computation on one core. Splitting the batch (reward) axis across
several host devices uses all cores; on GPUs the same code shards across GPUs. Call
:func:`use_host_devices` before JAX starts its backend (before the first computation)::

    import rabrl_jax
    rabrl_jax.use_host_devices()  # one CPU device per core
"""

from __future__ import annotations

import functools
import os
import warnings

import jax
import numpy as np
from jax.sharding import Mesh, PartitionSpec

from rabrl_jax.engine import programs


def use_host_devices(n: int | None = None) -> int:
    """Ask JAX for ``n`` CPU devices (default: the number of cores), before backend start.

    Returns the number requested. Has no effect (and does not fail) when the backend has
    already started; then the devices JAX already has are used, with a ``RuntimeWarning``
    saying so (it was silent: the caller went on believing it had ``n`` devices).
    """
    n = int(n or os.cpu_count() or 1)
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    try:
        jax.config.update("jax_num_cpu_devices", n)
    except Exception:  # noqa: BLE001 - backend already initialised: keep what is there
        have = len(jax.local_devices())
        if have != n:
            warnings.warn(
                f"use_host_devices({n}): the JAX backend has already started, with {have} "
                "device(s), and keeps them: call it before the first JAX computation",
                RuntimeWarning,
                stacklevel=2,
            )
    return n


def resolve_devices(devices=None) -> list:
    """``None`` means all local devices of the default backend; an int means the first ``n``."""
    local = jax.local_devices()
    if devices is None:
        return list(local)
    if isinstance(devices, int):
        if not 1 <= devices <= len(local):
            raise ValueError(f"devices={devices}, but {len(local)} local devices are available")
        return list(local[:devices])
    out = list(devices)
    if not out:
        raise ValueError("devices is empty")
    return out


@functools.lru_cache(maxsize=64)
def _sharded(fn, devices: tuple, n_replicated: int, options: tuple = ()):
    mesh = Mesh(np.array(devices), ("batch",))
    in_specs = (PartitionSpec("batch"),) + (PartitionSpec(),) * n_replicated
    return jax.jit(
        jax.shard_map(
            fn, mesh=mesh, in_specs=in_specs, out_specs=PartitionSpec("batch"), check_vma=False
        ),
        compiler_options=dict(options) or None,
    )


def batch_map(fn, devices, compiler_options: tuple = (), name: str | None = None) -> callable:
    """``fn(batch, *replicated)`` split along the leading axis of ``batch`` over ``devices``.

    Each device runs ``fn`` on its own slice (its own while-loops, no cross-device sync), so the
    leading axis must be a multiple of ``len(devices)``. ``fn`` must be hashable (a module-level
    function or a ``functools.partial`` of one with hashable arguments). ``compiler_options``:
    ``(name, value)`` pairs of XLA options for the compiled program (``jax.jit``'s).
    ``name``: a stable description of ``fn`` (what determines its program besides the
    arguments' shapes and dtypes); with it, and the compilation cache on, the compiled program
    is kept on disk and a later process loads it instead of tracing it
    (:mod:`rabrl_jax.engine.programs`).
    """
    devices = tuple(devices)
    options = tuple(compiler_options)
    full = f"{name} | options {options!r} | devices {[d.id for d in devices]!r}"

    def call(batch, *replicated):
        if len(devices) == 1:
            jitted = _single(fn, options)
        else:
            jitted = _sharded(fn, devices, len(replicated), options)
        if name is None:
            return jitted(batch, *replicated)
        return programs.cached_call(jitted, full, batch, *replicated)

    return call


@functools.lru_cache(maxsize=64)
def _single(fn, options: tuple = ()):
    return jax.jit(fn, compiler_options=dict(options) or None)
