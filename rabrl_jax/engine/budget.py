"""The plan of an exact-posterior solve and its guard rails, before anything runs.

Both :func:`rabrl_jax.discrete_posterior` and :func:`rabrl_jax.sweep` solve ``B x N'`` rows
(``B`` betas, ``N'`` distinct likelihoods of the reward space, see
:func:`rabrl_jax.engine.exact.prepare`) in chunks sized from a memory budget per device.
:func:`make_plan` gives the chunking, the memory per device, the host memory of the results
and a rough time (from the map size, the number of goals, an assumed number of value-iteration
sweeps and a throughput per platform); :func:`guard` refuses, with the estimate and what would
fit, a solve whose results do not fit in host memory, whose budget exceeds a device's memory,
or whose estimated time exceeds ``max_seconds``. :class:`ExecutionSettings` holds how a solve
runs (never what it computes).
"""

from __future__ import annotations

import dataclasses
import math
import os

import jax
import numpy as np

from rabrl_jax.engine.mdp import solver_for

__all__ = [
    "DEFAULT_MAX_SECONDS",
    "DEFAULT_MEMORY_BUDGET",
    "DEFAULT_THROUGHPUT",
    "ExecutionSettings",
    "SweepEstimate",
    "bytes_per_vector",
    "check_processes",
    "chunk_size_for",
    "format_bytes",
    "format_duration",
    "guard",
    "make_plan",
    "sub_batch_for",
]

DEFAULT_MEMORY_BUDGET = 1 << 30
"""Default memory budget per device for one chunk of the batched solve (1 GiB)."""

DEFAULT_MAX_SECONDS = 3600.0
"""Default limit on the estimated solving time of an exact posterior or a sweep (1 hour)."""

DEFAULT_THROUGHPUT = {"cpu": 2.0e9, "gpu": 2.0e10, "tpu": 2.0e10}
"""Rough cell-action updates per second, used for time estimates only: per machine on CPU (host
devices share the cores), per device on accelerators. Measure yours with
``benchmarks/bench_sweep.py`` and pass ``throughput=``."""

_BYTES_PER_CELL_FACTOR = 10  # live [H, W] arrays per (weight vector, goal) during a sweep
_HOST_BYTES_PER_ROW = 8  # float64 words per (row, demo/goal/feature) kept on the host


@dataclasses.dataclass(frozen=True)
class ExecutionSettings:
    """How an exact posterior or a sweep runs (none of these changes the result).

    Every entry point takes these fields as keyword arguments (``devices=2, progress=True``),
    or all at once as ``settings=ExecutionSettings(...)`` (keywords then override it).

    Attributes:
      devices: ``None`` (all local devices), a count, or a list of devices.
      memory_budget: bytes per device for one chunk.
      chunk_size: rows per chunk, overriding the memory budget (rounded up to a multiple of the
        device count).
      max_seconds: refuse a solve whose estimated time is longer (default 1 hour,
        :data:`DEFAULT_MAX_SECONDS`); ``None`` for no limit.
      throughput: cell-action updates per second for the estimate (default
        :data:`DEFAULT_THROUGHPUT`).
      host_memory: host memory available for the results (default: what the OS reports).
      processes: ``(index, count)`` to share a sweep between processes through a store;
        default ``(jax.process_index(), jax.process_count())``.
      wait_timeout: seconds to wait for other processes' chunks.
      progress: ``True`` for a tqdm bar over rows, or a tqdm-like object with ``update(n)``.
    """

    devices: object = None
    memory_budget: int = DEFAULT_MEMORY_BUDGET
    chunk_size: int | None = None
    max_seconds: float | None = DEFAULT_MAX_SECONDS
    throughput: float | None = None
    host_memory: int | None = None
    processes: tuple[int, int] | None = None
    wait_timeout: float = 24 * 3600.0
    progress: object = False

    def __post_init__(self):
        p = self.progress
        if not (
            p is None or isinstance(p, bool | np.bool_) or callable(getattr(p, "update", None))
        ):
            # progress="yes" reached the solve and failed there: 'str' object has no
            # attribute 'update'
            raise ValueError(
                f"progress must be True, False or a tqdm-like object with update(n), got {p!r}"
            )

    @classmethod
    def make(
        cls, settings: ExecutionSettings | None = None, *, what: str = "execution", **overrides
    ) -> ExecutionSettings:
        """``settings`` (default: the defaults) with the named fields replaced.

        Args:
          what: names the caller in the error (``"unknown sweep setting(s)"``).

        Raises:
          TypeError: on a name that is not a field.
        """
        base = cls() if settings is None else settings
        if not isinstance(base, cls):
            raise TypeError(f"settings must be ExecutionSettings, got {type(base).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(overrides) - names)
        if unknown:
            raise TypeError(
                f"unknown {what} setting(s) {unknown}; the settings are {sorted(names)}"
            )
        return dataclasses.replace(base, **overrides) if overrides else base

    def only(self, name: str, what: str):
        """The value of setting ``name``, after checking that no other setting was changed
        from its default (``what`` does not use them).

        Raises:
          TypeError: naming the settings ``what`` does not use.
        """
        default = type(self)()
        other = [
            f.name
            for f in dataclasses.fields(self)
            if f.name != name and getattr(self, f.name) != getattr(default, f.name)
        ]
        if other:
            raise TypeError(f"{what} uses only the execution setting {name!r}, got {other}")
        return getattr(self, name)


@dataclasses.dataclass(frozen=True)
class SweepEstimate:
    """What an exact posterior or a sweep will cost, before it runs.

    Attributes:
      num_rows: ``B * N'`` (beta, weight vector) solves.
      num_betas: ``B``.
      space_size: ``N = |W|^D``.
      num_values: ``|W|``.
      num_features: ``D``.
      solved_size: ``N' = |W|^{D'}``: the distinct likelihoods, over the ``D'`` features that
        the demonstrations' maps hold (``N' = N`` when every feature occurs).
      num_goals: ``G`` distinct goals (one value iteration each per row).
      num_devices: devices per process.
      num_processes: processes sharing the sweep.
      chunk: rows per chunk (a multiple of ``num_devices``).
      num_chunks: chunks in all.
      device_bytes: estimated working memory per device for one chunk.
      host_bytes: estimated host memory for the results (over all ``B * N`` rows).
      sweeps: assumed value-iteration sweeps per solve.
      cell_action_updates: ``rows x goals x cells x actions x sweeps``.
      throughput: assumed cell-action updates per second for this process.
      seconds: estimated wall time of the value iterations (rough), without the
        compilation (seconds to a minute, once per chunk shape and goal count).
    """

    num_rows: int
    num_betas: int
    space_size: int
    num_values: int
    num_features: int
    solved_size: int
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
        distinct = (
            ""
            if self.solved_size == self.space_size
            else f" ({self.solved_size} distinct likelihoods)"
        )
        return (
            f"{self.num_betas} betas x {self.space_size} weight vectors{distinct} = "
            f"{self.num_rows} solves x {self.num_goals} goal(s) in {self.num_chunks} chunk(s) of "
            f"{self.chunk} on {self.num_devices} device(s) x {self.num_processes} process(es); "
            f"about {format_bytes(self.device_bytes)} per device, "
            f"{format_bytes(self.host_bytes)} of results, ~{format_duration(self.seconds)} of "
            "solving (rough), plus compilation (seconds to a minute, once per chunk shape)"
        )


def format_bytes(n: float) -> str:
    """A byte count for people: ``"1.5 MiB"``."""
    if n >= 2**30:
        return f"{n / 2**30:.2f} GiB"
    if n >= 2**20:
        return f"{n / 2**20:.1f} MiB"
    return f"{n / 2**10:.1f} KiB"


def format_duration(seconds: float) -> str:
    """Seconds for people: ``"42 s"``, ``"12 min"``, ``"3.5 h"`` or ``"13.6 days"``."""
    s = float(seconds)
    if s < 120:
        return f"{s:.0f} s"
    if s < 7200:
        return f"{s / 60:.0f} min"
    if s < 3 * 86400:
        return f"{s / 3600:.1f} h"
    return f"{s / 86400:.1f} days"


def bytes_per_vector(mdp, num_goals: int) -> int:
    """Estimated working memory of one (weight vector x all goals) solve."""
    H, W = mdp.shape
    return _BYTES_PER_CELL_FACTOR * num_goals * (H + 2) * (W + 2) * mdp.dtype.itemsize


def sub_batch_for(mdp, st) -> int:
    """(Weight vector, goal) pairs per sub-batch: the solver's working set
    (:attr:`~rabrl_jax.engine.mdp.Solver.sub_batch_bytes`) over one pair's on the map's
    :attr:`~rabrl_jax.engine.mdp.GridMDP.bucket_shape`, so that every map of a bucket and
    every goal count gets the same sub-batch, hence the same compiled program
    (:mod:`rabrl_jax.engine.mdp.pairs`).

    A chunk's pairs are solved in sub-batches, each with its own while-loops: the sweeps then
    run from cache, and a pair stops when it has converged instead of waiting for the slowest
    of the whole chunk."""
    Hb, Wb = mdp.bucket_shape
    per = _BYTES_PER_CELL_FACTOR * (Hb + 2) * (Wb + 2) * mdp.dtype.itemsize
    return max(1, solver_for(st).sub_batch_bytes // per)


def chunk_size_for(mdp, num_goals: int, memory_budget: int, num_devices: int) -> int:
    """Weight vectors per chunk (a multiple of ``num_devices``) for a per-device budget.

    Raises:
      ValueError: when not even one weight vector per device fits, saying what budget would.
    """
    per = bytes_per_vector(mdp, num_goals)
    per_dev = int(memory_budget) // per
    if per_dev < 1:
        H, W = mdp.shape
        raise ValueError(
            f"one weight vector needs about {per / 2**20:.1f} MiB ({num_goals} goals on a "
            f"{H}x{W} map) but memory_budget is {memory_budget / 2**20:.1f} MiB per device: "
            f"set memory_budget >= {per} bytes"
        )
    return per_dev * num_devices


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


def _assumed_sweeps(mdp, st) -> int:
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
    mdp,
    num_goals: int,
    num_demos: int,
    space,
    solved_size: int,
    num_betas: int,
    devs: list,
    settings: ExecutionSettings,
    processes: tuple[int, int],
    st,
) -> SweepEstimate:
    """Chunking, memory and time of ``num_betas x solved_size`` solves on ``devs``, with the
    results held over the whole ``num_betas x space.size`` space."""
    ndev = len(devs)
    max_chunk = chunk_size_for(mdp, num_goals, settings.memory_budget, ndev)
    chunk_size = settings.chunk_size
    if chunk_size is not None:
        if int(chunk_size) != chunk_size or chunk_size < 1:
            raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
        max_chunk = -(-int(chunk_size) // ndev) * ndev
    rows = num_betas * solved_size
    chunk = _balanced_chunk(rows, max_chunk, ndev, processes[1])
    host_bytes = (
        num_betas * space.size * (num_demos + 2 * num_goals + space.num_features + 6)
        + space.size * space.num_features
    ) * _HOST_BYTES_PER_ROW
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
        num_values=space.num_values,
        num_features=space.num_features,
        solved_size=solved_size,
        num_goals=num_goals,
        num_devices=ndev,
        num_processes=processes[1],
        chunk=chunk,
        num_chunks=-(-rows // chunk),
        device_bytes=bytes_per_vector(mdp, num_goals) * (chunk // ndev),
        host_bytes=host_bytes,
        sweeps=sweeps,
        cell_action_updates=updates,
        throughput=float(throughput),
        seconds=updates / processes[1] / float(throughput),
    )


def guard(est: SweepEstimate, devs: list, settings: ExecutionSettings, *, what: str) -> None:
    """Refuse a solve that cannot fit, with the estimate and what would make it fit.

    Args:
      what: ``"sweep"`` or ``"reward space"``: how the messages name what is too large.

    Raises:
      ValueError: when the results do not fit in host memory, the memory budget exceeds a
        device's memory, or the estimated time exceeds ``settings.max_seconds``.
    """
    host = _host_available() if settings.host_memory is None else int(settings.host_memory)
    total = est.num_betas * est.space_size
    if host is not None and est.host_bytes > host:
        fit = int(host // (est.host_bytes / total))
        hint = (
            f"e.g. {fit // est.space_size} betas at a time"
            if fit >= est.space_size
            else "fewer values or features, or MCMC (rabrl_jax.mcmc_posterior)"
        )
        raise ValueError(
            f"{what} too large: {est.num_betas} beta(s) x {est.space_size} weight vectors need "
            f"about {format_bytes(est.host_bytes)} of host memory for the results but "
            f"{format_bytes(host)} is available; about {fit} (beta, weight vector) pairs would "
            f"fit ({hint})"
        )
    cap = _device_capacity(devs[0])
    if cap is not None and est.device_bytes > cap:
        raise ValueError(
            f"memory_budget {format_bytes(settings.memory_budget)} per device is more than the "
            f"device has ({format_bytes(cap)}): set memory_budget <= {cap} bytes"
        )
    if devs[0].platform == "cpu" and host is not None:
        need = est.device_bytes * est.num_devices + est.host_bytes
        if need > host:
            fit = max(int((host - est.host_bytes) // max(est.num_devices, 1)), 0)
            raise ValueError(
                f"{what} too large: {est.num_devices} host device(s) x "
                f"{format_bytes(est.device_bytes)} per chunk plus {format_bytes(est.host_bytes)} "
                f"of results need {format_bytes(need)} but {format_bytes(host)} is available: "
                f"set memory_budget <= {fit} bytes"
            )
    _guard_time(est, settings.max_seconds, what)


def _guard_time(est: SweepEstimate, max_seconds, what: str) -> None:
    """Refuse an estimated solving time over ``max_seconds`` (``None``: no limit)."""
    if max_seconds is None or est.seconds <= float(max_seconds):
        return
    fit = int(est.num_rows * float(max_seconds) / est.seconds)
    K = est.num_values
    d_fit = int(math.floor(math.log(max(fit, 1)) / math.log(K))) if fit >= K else 0
    head = "sweep too long" if what == "sweep" else f"{what} too large"
    raise ValueError(
        f"{head}: estimated ~{format_duration(est.seconds)} for {est.num_betas} beta(s) x "
        f"{est.space_size} weight vectors ({est.num_rows} solves, rough estimate: "
        f"{est.cell_action_updates:.3g} cell-action updates at {est.throughput:.3g}/s), over "
        f"max_seconds={float(max_seconds):g}; about {fit} weight vectors would fit "
        f"({K} values ^ {d_fit} features): use fewer betas, values or features, more devices "
        "or processes, MCMC (rabrl_jax.mcmc_posterior), or raise max_seconds"
    )
