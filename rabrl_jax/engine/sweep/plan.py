"""The plan of a sweep and its guard rails: chunk sizes, memory and time, before anything runs.

:func:`estimate_sweep` gives the memory per device, the host memory of the results and a rough
time (from the map size, the number of goals, an assumed number of value-iteration sweeps and a
throughput per platform). :func:`guard` refuses, with the estimate and what would fit, a sweep
whose results do not fit in host memory, whose budget exceeds a device's memory, or whose
estimated time exceeds ``max_seconds``.
"""

from __future__ import annotations

import dataclasses
import os

import jax

from rabrl_jax.engine import posterior as posterior_
from rabrl_jax.engine.devices import resolve_devices
from rabrl_jax.engine.mdp import GridMDP, SolverOptions, SolveSpec, demo_arrays
from rabrl_jax.engine.posterior import DEFAULT_MEMORY_BUDGET, RewardSpace
from rabrl_jax.engine.validation import check_betas

__all__ = [
    "DEFAULT_THROUGHPUT",
    "SweepEstimate",
    "SweepSettings",
    "check_processes",
    "estimate_sweep",
    "guard",
    "make_plan",
]

DEFAULT_THROUGHPUT = {"cpu": 2.0e9, "gpu": 2.0e10, "tpu": 2.0e10}
"""Rough cell-action updates per second, used for time estimates only: per machine on CPU (host
devices share the cores), per device on accelerators. Measure yours with
``benchmarks/bench_sweep.py`` and pass ``throughput=``."""

_HOST_BYTES_PER_ROW = 8  # float64 words per (row, demo/goal/feature) kept on the host


@dataclasses.dataclass(frozen=True)
class SweepSettings:
    """How a sweep runs (not what it computes: none of these changes the result).

    Attributes:
      devices: ``None`` (all local devices), a count, or a list of devices.
      memory_budget: bytes per device for one chunk.
      chunk_size: rows per chunk, overriding the memory budget (rounded up to a multiple of the
        device count).
      max_seconds: refuse a sweep whose estimated time is longer.
      throughput: cell-action updates per second for the estimate (default
        :data:`DEFAULT_THROUGHPUT`).
      host_memory: host memory available for the results (default: what the OS reports).
      processes: ``(index, count)`` to share the sweep between processes through a store;
        default ``(jax.process_index(), jax.process_count())``.
      wait_timeout: seconds to wait for other processes' chunks.
      progress: ``True`` for a tqdm bar over rows, or a tqdm-like object with ``update(n)``.
    """

    devices: object = None
    memory_budget: int = DEFAULT_MEMORY_BUDGET
    chunk_size: int | None = None
    max_seconds: float | None = None
    throughput: float | None = None
    host_memory: int | None = None
    processes: tuple[int, int] | None = None
    wait_timeout: float = 24 * 3600.0
    progress: object = False

    @classmethod
    def make(cls, settings: SweepSettings | None = None, **overrides) -> SweepSettings:
        """``settings`` (default: the defaults) with the named fields replaced.

        Raises:
          TypeError: on a name that is not a field.
        """
        base = cls() if settings is None else settings
        if not isinstance(base, cls):
            raise TypeError(f"settings must be SweepSettings, got {type(base).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(overrides) - names)
        if unknown:
            raise TypeError(f"unknown sweep setting(s) {unknown}; the settings are {sorted(names)}")
        return dataclasses.replace(base, **overrides) if overrides else base


@dataclasses.dataclass(frozen=True)
class SweepEstimate:
    """What a sweep will cost, before it runs.

    Attributes:
      num_rows: ``B * N`` (beta, weight vector) pairs to solve.
      num_betas: ``B``.
      space_size: ``N = |W|^D``.
      num_goals: ``G`` distinct goals (one value iteration each per row).
      num_devices: devices per process.
      num_processes: processes sharing the sweep.
      chunk: rows per chunk (a multiple of ``num_devices``).
      num_chunks: chunks in all.
      device_bytes: estimated working memory per device for one chunk.
      host_bytes: estimated host memory for the results.
      sweeps: assumed value-iteration sweeps per solve.
      cell_action_updates: ``rows x goals x cells x actions x sweeps``.
      throughput: assumed cell-action updates per second for this process.
      seconds: estimated wall time of the value iterations (rough), without the
        compilation (seconds to a minute, once per chunk shape and goal count).
    """

    num_rows: int
    num_betas: int
    space_size: int
    num_goals: int
    num_devices: int
    num_processes: int
    chunk: int
    num_chunks: int
    device_bytes: int
    host_bytes: int
    sweeps: int
    cell_action_updates: float
    throughput: float
    seconds: float

    def summary(self) -> str:
        """One line for logs and the CLI."""
        return (
            f"{self.num_betas} betas x {self.space_size} weight vectors = {self.num_rows} solves "
            f"x {self.num_goals} goal(s) in {self.num_chunks} chunk(s) of {self.chunk} on "
            f"{self.num_devices} device(s) x {self.num_processes} process(es); about "
            f"{mib(self.device_bytes)} per device, {mib(self.host_bytes)} of results, "
            f"~{duration(self.seconds)} of solving (rough), plus compilation (seconds to a "
            "minute, once per chunk shape)"
        )


def mib(n: float) -> str:
    """A byte count for people: ``"1.5 MiB"``."""
    if n >= 2**30:
        return f"{n / 2**30:.2f} GiB"
    if n >= 2**20:
        return f"{n / 2**20:.1f} MiB"
    return f"{n / 2**10:.1f} KiB"


def duration(s: float) -> str:
    """Seconds for people: ``"90 s"``, ``"12 min"``, ``"3.5 h"``."""
    if s < 120:
        return f"{s:.0f} s"
    if s < 7200:
        return f"{s / 60:.0f} min"
    return f"{s / 3600:.1f} h"


def check_processes(processes) -> tuple[int, int]:
    """``(index, count)`` of this process (``None``: from :mod:`jax`).

    Raises:
      ValueError: unless ``0 <= index < count``.
    """
    if processes is None:
        return int(jax.process_index()), int(jax.process_count())
    try:
        index, count = (int(v) for v in processes)
    except (TypeError, ValueError) as e:
        raise ValueError(f"processes must be (index, count), got {processes!r}") from e
    if count < 1 or not 0 <= index < count:
        raise ValueError(f"processes must satisfy 0 <= index < count, got {processes!r}")
    return index, count


def _assumed_sweeps(mdp: GridMDP, st: SolveSpec) -> int:
    """Soft value iteration spreads one cell per sweep from the goal, then converges
    geometrically: about three times the longer side (measured: 116 sweeps on 32x32, 240 on
    64x64 maps), capped by ``max_iters``."""
    if st.horizon is not None:
        return int(st.horizon)
    return int(min(st.max_iters, 3 * max(mdp.shape) + 32))


def _host_available() -> int | None:
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return None


def _device_capacity(dev) -> int | None:
    """Memory of one accelerator (``None`` on CPU or when unknown)."""
    if dev.platform == "cpu":
        return None
    try:
        stats = dev.memory_stats() or {}
    except Exception:  # noqa: BLE001 - not every backend reports memory
        return None
    limit = stats.get("bytes_limit")
    return int(limit) if limit else None


def _balanced_chunk(total: int, max_chunk: int, ndev: int, nproc: int = 1) -> int:
    """Rows per chunk: at most ``max_chunk``, a multiple of ``ndev``, with chunks of about
    equal size so that the padding of the last one is small, and (when there are enough rows)
    a number of chunks that is a multiple of ``nproc`` so that processes get equal shares."""
    num = max(1, -(-total // max_chunk))
    if nproc > 1 and total >= nproc * ndev:
        num = -(-num // nproc) * nproc
    per = -(-total // num)
    return min(max_chunk, -(-per // ndev) * ndev)


def make_plan(
    mdp: GridMDP,
    num_goals: int,
    num_demos: int,
    space: RewardSpace,
    num_betas: int,
    devs: list,
    settings: SweepSettings,
    processes: tuple[int, int],
    st: SolveSpec,
) -> SweepEstimate:
    """Chunking, memory and time of a sweep of ``num_betas x space.size`` rows on ``devs``."""
    ndev = len(devs)
    max_chunk = posterior_.chunk_size_for(mdp, num_goals, settings.memory_budget, ndev)
    chunk_size = settings.chunk_size
    if chunk_size is not None:
        if int(chunk_size) != chunk_size or chunk_size < 1:
            raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
        max_chunk = -(-int(chunk_size) // ndev) * ndev
    rows = num_betas * space.size
    chunk = _balanced_chunk(rows, max_chunk, ndev, processes[1])
    per_vec = posterior_.bytes_per_vector(mdp, num_goals)
    host_bytes = (
        rows * (num_demos + 2 * num_goals + space.num_features + 6) * _HOST_BYTES_PER_ROW
        + space.size * space.num_features * 8
    )
    sweeps = _assumed_sweeps(mdp, st)
    H, W = mdp.shape
    updates = float(rows) * num_goals * H * W * mdp.num_actions * sweeps
    platform = devs[0].platform
    throughput = settings.throughput
    if throughput is None:
        base = DEFAULT_THROUGHPUT.get(platform, DEFAULT_THROUGHPUT["gpu"])
        throughput = base if platform == "cpu" else base * ndev
    return SweepEstimate(
        num_rows=rows,
        num_betas=num_betas,
        space_size=space.size,
        num_goals=num_goals,
        num_devices=ndev,
        num_processes=processes[1],
        chunk=chunk,
        num_chunks=-(-rows // chunk),
        device_bytes=per_vec * (chunk // ndev),
        host_bytes=host_bytes,
        sweeps=sweeps,
        cell_action_updates=updates,
        throughput=float(throughput),
        seconds=updates / processes[1] / float(throughput),
    )


def guard(est: SweepEstimate, devs: list, settings: SweepSettings) -> None:
    """Refuse a sweep that cannot fit, with the estimate and what would make it fit.

    Raises:
      ValueError: when the results do not fit in host memory, the memory budget exceeds a
        device's memory, or the estimated time exceeds ``settings.max_seconds``.
    """
    host_memory, max_seconds = settings.host_memory, settings.max_seconds
    host = _host_available() if host_memory is None else int(host_memory)
    if host is not None and est.host_bytes > host:
        per_row = est.host_bytes / est.num_rows
        fit = int(host // per_row)
        hint = (
            f"e.g. {fit // est.space_size} betas at a time"
            if fit >= est.space_size
            else "fewer values or features, or MCMC (rabrl_jax.mcmc_posterior)"
        )
        raise ValueError(
            f"sweep too large: {est.num_betas} betas x {est.space_size} weight vectors need about "
            f"{mib(est.host_bytes)} of host memory for the results but {mib(host)} is "
            f"available; about {fit} (beta, weight vector) pairs would fit ({hint})"
        )
    cap = _device_capacity(devs[0])
    if cap is not None and est.device_bytes > cap:
        raise ValueError(
            f"memory_budget {mib(settings.memory_budget)} per device is more than the device has "
            f"({mib(cap)}): set memory_budget <= {cap} bytes"
        )
    if devs[0].platform == "cpu" and host is not None:
        need = est.device_bytes * est.num_devices + est.host_bytes
        if need > host:
            fit = max(int((host - est.host_bytes) // max(est.num_devices, 1)), 0)
            raise ValueError(
                f"sweep too large: {est.num_devices} host device(s) x {mib(est.device_bytes)} "
                f"per chunk plus {mib(est.host_bytes)} of results need {mib(need)} but "
                f"{mib(host)} is available: set memory_budget <= {fit} bytes"
            )
    if max_seconds is not None and est.seconds > max_seconds:
        fit = int(est.num_rows * max_seconds / est.seconds)
        raise ValueError(
            f"sweep too long: estimated ~{duration(est.seconds)} ({est.cell_action_updates:.3g} "
            f"cell-action updates at {est.throughput:.3g}/s) exceeds max_seconds={max_seconds:g}; "
            f"about {fit} of the {est.num_rows} (beta, weight vector) pairs would fit: use fewer "
            f"betas, values or features, more devices or processes, or raise max_seconds"
        )


def estimate_sweep(
    mdp: GridMDP,
    demos,
    space: RewardSpace,
    *,
    betas,
    options: SolverOptions | None = None,
    settings: SweepSettings | None = None,
    **overrides,
) -> SweepEstimate:
    """Estimate memory and time of :func:`rabrl_jax.sweep` without running it.

    Args:
      mdp, demos, space, betas, options: as :func:`rabrl_jax.sweep`.
      settings: :class:`SweepSettings` (``devices``, ``memory_budget``, ``chunk_size``,
        ``processes`` and ``throughput`` matter here).
      **overrides: fields of :class:`SweepSettings` to replace, e.g. ``devices=2``.

    Returns:
      :class:`SweepEstimate`.
    """
    cfg = SweepSettings.make(settings, **overrides)
    betas_arr, _ = check_betas(betas)
    arrays = demo_arrays(mdp, demos)
    return make_plan(
        mdp,
        int(arrays.goals.shape[0]),
        int(arrays.cells.shape[0]),
        space,
        betas_arr.size,
        resolve_devices(cfg.devices),
        cfg,
        check_processes(cfg.processes),
        mdp.static(options),
    )
