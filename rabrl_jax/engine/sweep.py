"""Sweeps over ``beta`` and ``epsilon`` on large reward spaces, on every device, resumable.

:func:`sweep` computes the exact posterior (SPEC 4) for every ``beta`` in one batched pass
over the ``[B * N]`` axis of (beta, weight vector) pairs, then the marginals, entropies and
risk-averse weights (SPEC 5) for every ``(beta, epsilon)`` cell. ``epsilon`` does not change
the posterior, so the epsilon axis costs no value iteration (:meth:`SweepResult.select` gives
weights for further epsilons at no cost either). Given test cases (start, goal) and the
dangerous feature, it also plans on the costmap of each cell's weights and reports the risk
and path length (SPEC 7).

Devices
-------
The ``[B * N]`` axis is cut into chunks sized from a memory budget per device, and each chunk
is split across all local devices by :func:`rabrl_jax.engine.devices.batch_map` (``jax.shard_map``
over a 1-D ``Mesh`` with axis ``"batch"``; each device runs its own while-loops, no
collectives). On CPU, ask for one host device per core before JAX starts::

    import rabrl_jax
    rabrl_jax.use_host_devices(2)          # before the first JAX computation
    res = rabrl_jax.engine.sweep(mdp, demos, space, betas=..., epsilons=..., prior=...)

Measured on a 2-core machine with jax 0.10.2 (``benchmarks/bench_sweep.py``, 64x64 map, 32768
solves): XLA already runs one device's batched solve on both cores (CPU time / wall time 1.92),
and the sweep took 80.5 s on 1 and 80.5 s on 2 host devices (about 2.3e9 cell-action updates
per second either way), so two host devices are no faster there; they help where XLA leaves
cores idle, and the same code shards over several GPUs.

Nothing lost
------------
With ``store=DIR`` every finished chunk is written atomically (temporary file, ``fsync``,
``os.replace``) beside a manifest holding a hash of everything the chunks depend on (map,
demonstrations, reward space, step cost, solver options, dtype; see
:mod:`rabrl_jax.engine.store`). A sweep that is interrupted (Ctrl-C, ``kill -9``, a crash, a
lost node) and started again with the same inputs loads the finished chunks and computes only
the rest; the result is exactly equal to an uninterrupted run.
A store made with other inputs is refused, naming what differs.
Every stored row records its beta, so a later sweep with more or other betas (and the same step
cost: pass ``step_cost=`` explicitly, since by default it follows the largest beta) solves only
the new betas. The prior, the epsilons and the test cases are applied after the likelihoods and
are not part of the hash: the same store serves sweeps that differ only in those.

Several hosts
-------------
The store is also how several processes (hosts) share a sweep: each process computes the chunks
``k`` with ``k % num_processes == process_index`` on its own local devices, writes them to a
store on a shared file system, waits for the others' chunks, and assembles the same result.
With ``jax.distributed`` the process index and count come from JAX::

    # on every host (here host i of 4), with the store on a shared file system:
    import jax, rabrl_jax
    jax.distributed.initialize(coordinator_address="host0:1234", num_processes=4, process_id=i)
    res = rabrl_jax.engine.sweep(mdp, demos, space, betas=betas, epsilons=eps, prior=prior,
                          store="/shared/sweeps/run1")

(on SLURM or Cloud TPU ``jax.distributed.initialize()`` finds these by itself). Without
``jax.distributed`` pass ``processes=(i, n)`` explicitly, e.g. from a job array index (on the
command line: ``rabrl sweep ... --store /shared/run1 --process i/n``). Chunk
sizes come from each host's memory budget and device count, so use the same on every host. A
host that dies loses only its unfinished chunks: start it again (or any process with
``processes=(0, 1)``) to finish them.

Guard rails
-----------
Before anything runs, :func:`estimate_sweep` gives the memory per device, the host memory of the
results and a rough time (from the map size, the number of goals, an assumed number of sweeps
and a throughput per platform); :func:`sweep` refuses, with the estimate and what would fit,
a sweep whose results do not fit in host memory, whose budget exceeds a device's memory, or
whose estimated time exceeds ``max_seconds``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Sequence

import jax
import numpy as np

from rabrl_jax.engine import posterior as _posterior
from rabrl_jax.engine import priors as _priors
from rabrl_jax.engine import selection
from rabrl_jax.engine.devices import resolve_devices
from rabrl_jax.engine.mdp import GridMDP, SolverOptions, as_demo_list, demo_arrays
from rabrl_jax.engine.posterior import DEFAULT_MEMORY_BUDGET, Posterior, RewardSpace
from rabrl_jax.engine.store import Chunk, ChunkStore, StoreMismatch, beta_bits, digest
from rabrl_jax.engine.validation import check_betas, check_epsilon

__all__ = [
    "SweepEstimate",
    "SweepResult",
    "SweepStats",
    "estimate_sweep",
    "sweep",
    "parse_range",
    "DEFAULT_THROUGHPUT",
]

DEFAULT_THROUGHPUT = {"cpu": 2.0e9, "gpu": 2.0e10, "tpu": 2.0e10}
"""Rough cell-action updates per second, used for time estimates only: per machine on CPU (host
devices share the cores), per device on accelerators. Measure yours with
``benchmarks/bench_sweep.py`` and pass ``throughput=``."""

_HOST_BYTES_PER_ROW = 8  # float64 words per (row, demo/goal/feature) kept on the host


# ----------------------------------------------------------------------------------------------
# estimates and guard rails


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
      seconds: estimated wall time (rough).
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
            f"{_mib(self.device_bytes)} per device, {_mib(self.host_bytes)} of results, "
            f"~{_duration(self.seconds)} (rough)"
        )


def _mib(n: float) -> str:
    if n >= 2**30:
        return f"{n / 2**30:.2f} GiB"
    if n >= 2**20:
        return f"{n / 2**20:.1f} MiB"
    return f"{n / 2**10:.1f} KiB"


def _duration(s: float) -> str:
    if s < 120:
        return f"{s:.0f} s"
    if s < 7200:
        return f"{s / 60:.0f} min"
    return f"{s / 3600:.1f} h"


def _assumed_sweeps(mdp: GridMDP, st) -> int:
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


def _plan(
    mdp: GridMDP,
    num_goals: int,
    num_demos: int,
    space: RewardSpace,
    num_betas: int,
    devs: list,
    memory_budget: int,
    chunk_size: int | None,
    processes: tuple[int, int],
    throughput: float | None,
    st,
) -> SweepEstimate:
    ndev = len(devs)
    max_chunk = _posterior.chunk_size_for(mdp, num_goals, memory_budget, ndev)
    if chunk_size is not None:
        if int(chunk_size) != chunk_size or chunk_size < 1:
            raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
        max_chunk = -(-int(chunk_size) // ndev) * ndev
    rows = num_betas * space.size
    chunk = _balanced_chunk(rows, max_chunk, ndev, processes[1])
    num_chunks = -(-rows // chunk)
    per_vec = _posterior.bytes_per_vector(mdp, num_goals)
    device_bytes = per_vec * (chunk // ndev)
    host_bytes = (
        rows * (num_demos + 2 * num_goals + space.num_features + 6) * _HOST_BYTES_PER_ROW
        + space.size * space.num_features * 8
    )
    sweeps = _assumed_sweeps(mdp, st)
    H, W = mdp.shape
    updates = float(rows) * num_goals * H * W * mdp.num_actions * sweeps
    platform = devs[0].platform
    if throughput is None:
        base = DEFAULT_THROUGHPUT.get(platform, DEFAULT_THROUGHPUT["gpu"])
        throughput = base if platform == "cpu" else base * ndev
    seconds = updates / processes[1] / float(throughput)
    return SweepEstimate(
        rows,
        num_betas,
        space.size,
        num_goals,
        ndev,
        processes[1],
        chunk,
        num_chunks,
        device_bytes,
        host_bytes,
        sweeps,
        updates,
        float(throughput),
        seconds,
    )


def _guard(
    est: SweepEstimate,
    devs: list,
    memory_budget: int,
    max_seconds: float | None,
    host_memory: int | None,
) -> None:
    """Refuse a sweep that cannot fit, with the estimate and what would make it fit."""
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
            f"{_mib(est.host_bytes)} of host memory for the results but {_mib(host)} is "
            f"available; about {fit} (beta, weight vector) pairs would fit ({hint})"
        )
    cap = _device_capacity(devs[0])
    if cap is not None and est.device_bytes > cap:
        raise ValueError(
            f"memory_budget {_mib(memory_budget)} per device is more than the device has "
            f"({_mib(cap)}): set memory_budget <= {cap} bytes"
        )
    if devs[0].platform == "cpu" and host is not None:
        need = est.device_bytes * est.num_devices + est.host_bytes
        if need > host:
            fit = max(int((host - est.host_bytes) // max(est.num_devices, 1)), 0)
            raise ValueError(
                f"sweep too large: {est.num_devices} host device(s) x {_mib(est.device_bytes)} "
                f"per chunk plus {_mib(est.host_bytes)} of results need {_mib(need)} but "
                f"{_mib(host)} is available: set memory_budget <= {fit} bytes"
            )
    if max_seconds is not None and est.seconds > max_seconds:
        fit = int(est.num_rows * max_seconds / est.seconds)
        raise ValueError(
            f"sweep too long: estimated ~{_duration(est.seconds)} ({est.cell_action_updates:.3g} "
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
    devices=None,
    memory_budget: int = DEFAULT_MEMORY_BUDGET,
    chunk_size: int | None = None,
    processes: tuple[int, int] | None = None,
    throughput: float | None = None,
) -> SweepEstimate:
    """Estimate memory and time of :func:`sweep` without running it.

    Args: as :func:`sweep`.

    Returns:
      :class:`SweepEstimate`.
    """
    betas_arr = _check_betas(betas)
    arrays = demo_arrays(mdp, demos)
    devs = resolve_devices(devices)
    return _plan(
        mdp,
        int(arrays.goals.shape[0]),
        int(arrays.cells.shape[0]),
        space,
        betas_arr.size,
        devs,
        memory_budget,
        chunk_size,
        _check_processes(processes),
        throughput,
        mdp.static(options),
    )


# ----------------------------------------------------------------------------------------------
# results


@dataclasses.dataclass(frozen=True)
class SweepStats:
    """How a sweep ran.

    Attributes:
      num_chunks: chunks in the plan.
      chunk: rows per chunk.
      computed_chunks: chunks solved in this call (by this process).
      loaded_rows: rows read from the store instead of solved.
      num_devices: devices per process.
      seconds: wall time of the whole call.
      solve_seconds: wall time spent in value iteration.
      cell_action_updates: useful updates done by the solves of this call (``sum`` over rows
        and goals of ``sweeps x cells x actions``).
      executed_updates: updates the devices executed, padding included: a batched solve runs
        until its slowest row on each device has converged (``executed >= useful``).
      estimate: the :class:`SweepEstimate` made before running.
    """

    num_chunks: int
    chunk: int
    computed_chunks: int
    loaded_rows: int
    num_devices: int
    seconds: float
    solve_seconds: float
    cell_action_updates: float
    executed_updates: float
    estimate: SweepEstimate


@dataclasses.dataclass(frozen=True, eq=False)
class SweepResult:
    """Everything a ``beta x epsilon`` sweep gives (``B`` betas, ``E`` epsilons, ``D``
    features, ``K`` values, ``T`` test cases).

    Attributes:
      posterior: :class:`rabrl_jax.Posterior` with a leading ``[B]`` axis.
      betas: ``[B]``.
      epsilons: ``[E]``.
      marginals: ``[B, D, K]`` (3.13).
      entropy: ``[B, D]`` normalised marginal entropy (3.14).
      mean: ``[B, D]`` posterior mean weights.
      weights: ``[B, E, D]`` risk-averse weights (SPEC 5).
      risk: ``[B, E, T]`` fraction of the planned path on the dangerous feature, or ``None``.
      path_length: ``[B, E, T]`` planned path length in metres, or ``None``.
      test_names: ``T`` names of the test cases (empty without tests).
      stats: :class:`SweepStats`.
    """

    posterior: Posterior
    betas: np.ndarray
    epsilons: np.ndarray
    marginals: np.ndarray
    entropy: np.ndarray
    mean: np.ndarray
    weights: np.ndarray
    risk: np.ndarray | None
    path_length: np.ndarray | None
    test_names: tuple[str, ...]
    stats: SweepStats

    @property
    def values(self) -> np.ndarray:
        """``[K]`` the value set ``W``."""
        return self.posterior.space.values

    def select(self, epsilons) -> np.ndarray:
        """Risk-averse weights ``[B, E', D]`` for other epsilons; no value iteration."""
        eps = np.atleast_1d(np.asarray(epsilons, np.float64))
        return selection.select_weights(self.marginals, self.values, eps)

    def rows(self, feature_names: Sequence[str] | None = None) -> list[dict]:
        """The results table: one dict per ``(beta, epsilon)`` cell with the selected weight
        and entropy of each feature, and the mean risk and path length over the tests."""
        D = self.weights.shape[-1]
        names = list(feature_names) if feature_names is not None else [f"f{i}" for i in range(D)]
        if len(names) != D:
            raise ValueError(f"{len(names)} feature names for {D} features")
        out = []
        for b, beta in enumerate(self.betas):
            for e, eps in enumerate(self.epsilons):
                row = {"beta": float(beta), "epsilon": float(eps)}
                for i, n in enumerate(names):
                    row[f"weight_{n}"] = float(self.weights[b, e, i])
                for i, n in enumerate(names):
                    row[f"entropy_{n}"] = float(self.entropy[b, i])
                if self.risk is not None:
                    row["risk"] = float(np.mean(self.risk[b, e]))
                    row["path_length"] = float(np.mean(self.path_length[b, e]))
                out.append(row)
        return out


# ----------------------------------------------------------------------------------------------
# the sweep


def _check_betas(betas) -> np.ndarray:
    b, _ = check_betas(betas)
    return b


def _check_processes(processes) -> tuple[int, int]:
    if processes is None:
        return int(jax.process_index()), int(jax.process_count())
    try:
        index, count = (int(v) for v in processes)
    except (TypeError, ValueError) as e:
        raise ValueError(f"processes must be (index, count), got {processes!r}") from e
    if count < 1 or not 0 <= index < count:
        raise ValueError(f"processes must satisfy 0 <= index < count, got {processes!r}")
    return index, count


def input_key(mdp: GridMDP, arrays, space: RewardSpace, step_cost: float, st) -> dict:
    """``{name: digest}`` of every input the likelihood chunks depend on (the store's key).

    The betas are not in it: every stored row records its beta."""
    return {
        "map": digest(
            mdp.features_np,
            mdp.passable_np,
            mdp.connectivity,
            mdp.slip,
            str(mdp.dtype),
        ),
        "demonstrations": digest(*(np.asarray(a) for a in arrays)),
        "reward space": digest(space.values, space.num_features),
        "step cost": digest(float(step_cost)),
        "solver": digest(tuple(st)),
    }


def _fill_from_store(
    store: ChunkStore, arrays: tuple, done: np.ndarray, seen: set, betas: np.ndarray
) -> int:
    """Copy the rows of every finished chunk of ``store`` not in ``seen`` into ``arrays = (ll,
    conv, iters)`` (flat rows ``beta_index * N + vector``) where not yet ``done``; returns the
    number of rows newly filled. Chunks of any layout (another chunk size, other betas, another
    process) are used; rows of betas not in ``betas`` are ignored."""
    ll, conv, iters = arrays
    rows, M = ll.shape
    G = conv.shape[1]
    N = rows // betas.size
    position = {int(k): i for i, k in enumerate(beta_bits(betas))}
    filled = 0
    for name in store.names():
        if name in seen:
            continue
        seen.add(name)
        ch = store.load(name, M, G)
        if ch is None:
            continue
        pos = np.array([position.get(int(k), -1) for k in beta_bits(ch.betas)], np.int64)
        ok = (pos >= 0) & (ch.vectors >= 0) & (ch.vectors < N)
        flat = pos[ok] * N + ch.vectors[ok]
        new = ~done[flat]
        if not new.any():
            continue
        take = np.flatnonzero(ok)[new]
        flat = flat[new]
        ll[flat], conv[flat], iters[flat] = (
            ch.log_likelihood[take],
            ch.converged[take],
            ch.iters[take],
        )
        done[flat] = True
        filled += int(flat.size)
    return filled


def sweep(
    mdp: GridMDP,
    demos,
    space: RewardSpace,
    *,
    betas,
    epsilons,
    prior,
    step_cost: float | None = None,
    store=None,
    devices=None,
    memory_budget: int = DEFAULT_MEMORY_BUDGET,
    tests=None,
    dangerous: int | None = None,
    options: SolverOptions | None = None,
    chunk_size: int | None = None,
    max_seconds: float | None = None,
    throughput: float | None = None,
    host_memory: int | None = None,
    processes: tuple[int, int] | None = None,
    wait_timeout: float = 24 * 3600.0,
    progress=False,
) -> SweepResult:
    """A ``beta x epsilon`` sweep over the whole discrete reward space (SPEC 4-5, 7).

    Every beta is solved in one batched pass over the ``[B * N]`` axis (chunked, split over
    devices, optionally stored); the epsilons reuse the posterior.

    Args:
      mdp: the grid.
      demos: a :class:`Demonstration` or a sequence of them.
      space: the :class:`RewardSpace` (``N = |W|^D`` vectors).
      betas: ``[B]`` demonstrator confidences ``>= 0`` (a scalar is one beta).
      epsilons: ``[E]`` acceptable risks in ``[0, 1]``.
      prior: a prior from :mod:`rabrl_jax.engine.priors` or a log-prior array ``[N]``.
      step_cost: ``c``; ``None`` uses :func:`rabrl_jax.default_step_cost` for the largest beta.
      store: a directory for the resumable chunk store, or ``None``.
      devices: ``None`` (all local devices), a count, or a list of devices.
      memory_budget: bytes per device for one chunk.
      tests: optional test cases, each with ``start`` and ``goal`` cells (and optionally a
        ``name``), e.g. a scenario's ``tests``; needs ``dangerous``.
      dangerous: index of the dangerous feature for the risk metric (3.15).
      options: :class:`SolverOptions`.
      chunk_size: rows per chunk, overriding the memory budget (rounded up to a multiple of the
        device count).
      max_seconds: refuse a sweep whose estimated time is longer.
      throughput: cell-action updates per second for the estimate (default
        :data:`DEFAULT_THROUGHPUT`).
      host_memory: host memory available for the results (default: what the OS reports).
      processes: ``(index, count)`` to share the sweep between processes through ``store``;
        default ``(jax.process_index(), jax.process_count())``.
      wait_timeout: seconds to wait for other processes' chunks.
      progress: ``True`` for a tqdm bar over rows, or a tqdm-like object with ``update(n)``.

    Returns:
      :class:`SweepResult`.

    Raises:
      ValueError: on bad input, a sweep that does not fit (with the estimate and what would fit),
        a store made with other inputs, or the errors of :func:`rabrl_jax.discrete_posterior`.
    """
    t_start = time.perf_counter()
    if not isinstance(mdp, GridMDP):
        raise TypeError(f"mdp must be a GridMDP, got {type(mdp).__name__}")
    if not isinstance(space, RewardSpace):
        raise TypeError(f"space must be a RewardSpace, got {type(space).__name__}")
    if space.num_features != mdp.num_features:
        raise ValueError(
            f"the reward space has {space.num_features} features but the map has {mdp.num_features}"
        )
    betas_arr = _check_betas(betas)
    eps, _ = check_epsilon(epsilons)
    proc = _check_processes(processes)
    if proc[1] > 1 and store is None:
        raise ValueError("a sweep shared by several processes needs a store on a shared disk")
    prior = _priors.resolve(prior)
    demo_list = as_demo_list(demos)
    arrays = demo_arrays(mdp, demo_list)
    st = mdp.static(options)
    devs = resolve_devices(devices)
    c = _posterior.default_step_cost(mdp, space, betas_arr) if step_cost is None else step_cost
    c = float(c)
    if not math.isfinite(c):
        raise ValueError(f"step_cost must be finite, got {step_cost!r}")
    if tests is not None:
        tests = list(tests)
        if not tests:
            raise ValueError("tests is empty")
        if dangerous is None:
            raise ValueError("tests need the dangerous feature (dangerous=index) for the risk")
        if not isinstance(dangerous, int | np.integer) or not 0 <= dangerous < mdp.num_features:
            raise ValueError(
                f"dangerous={dangerous!r} is not a feature index (D={mdp.num_features})"
            )
        for k, t in enumerate(tests):
            for what in ("start", "goal"):
                r_, c_ = (int(v) for v in getattr(t, what))
                H_, W_ = mdp.shape
                if not (0 <= r_ < H_ and 0 <= c_ < W_) or not mdp.passable_np[r_, c_]:
                    raise ValueError(f"test {k}: {what} {(r_, c_)} is off the map or an obstacle")
    G, M = int(arrays.goals.shape[0]), int(arrays.cells.shape[0])

    est = _plan(
        mdp, G, M, space, betas_arr.size, devs, memory_budget, chunk_size, proc, throughput, st
    )
    _guard(est, devs, memory_budget, max_seconds, host_memory)

    log_prior = prior.log_prob(space)
    if not np.any(np.isfinite(log_prior)):
        raise ValueError("the prior gives probability 0 to every weight vector")

    N, B, D = space.size, betas_arr.size, space.num_features
    rows = B * N
    chunk = est.chunk
    grid = [(s, min(s + chunk, rows)) for s in range(0, rows, chunk)]
    ll = np.empty((rows, M), np.float64)
    conv = np.empty((rows, G), bool)
    iters = np.zeros((rows, G), np.int64)
    done = np.zeros(rows, bool)
    seen: set[str] = set()

    chunks = None
    if store is not None:
        H, W = mdp.shape
        info = {
            "map": f"{H}x{W}, D={D}, {mdp.connectivity}-connected, {mdp.dtype.name}",
            "betas": betas_arr.tolist(),
            "values": space.values.tolist(),
            "num_demonstrations": M,
            "num_goals": G,
            "step_cost": c,
            "rows": rows,
            "jax": jax.__version__,
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }
        try:
            chunks = ChunkStore(store, input_key(mdp, arrays, space, c, st), info)
        except StoreMismatch as e:
            old_c = e.info.get("step_cost")
            if step_cost is None and e.different == ["step cost"] and old_c is not None:
                raise ValueError(
                    f"{e} (the default step cost follows the largest beta: pass "
                    f"step_cost={old_c!r} to reuse this store with these betas)"
                ) from None
            raise
        _fill_from_store(chunks, (ll, conv, iters), done, seen, betas_arr)
    loaded = int(done.sum())

    mine = [r for k, r in enumerate(grid) if k % proc[1] == proc[0]]
    todo = [(s, e) for s, e in mine if not done[s:e].all()]

    bar, own_bar = None, False
    if progress is True:
        from tqdm.auto import tqdm

        bar = tqdm(total=rows, initial=loaded, unit="w", desc="sweep", smoothing=0.1)
        own_bar = True
    elif progress:
        bar = progress
        bar.update(loaded)

    weights_all = space.weights
    solve_seconds = 0.0
    updates = executed = 0.0
    per_dev = chunk // len(devs)
    H, W = mdp.shape
    cell_actions = H * W * mdp.num_actions
    try:
        for s, e in todo:
            idx = np.arange(s, e)
            block = np.empty((chunk, D), np.float64)  # one compiled shape for every chunk:
            block[: e - s] = betas_arr[idx // N, None] * weights_all[idx % N]
            block[e - s :] = block[e - s - 1]  # pad with a real row (converges like it)
            t0 = time.perf_counter()
            a, b, i = _posterior.solve_batch(mdp, arrays, block, c, st, chunk=chunk, devices=devs)
            solve_seconds += time.perf_counter() - t0
            slowest = i.reshape(len(devs), per_dev, G).max(axis=1)  # [devices, G]
            executed += float(slowest.sum()) * per_dev * cell_actions
            a, b, i = a[: e - s], b[: e - s], i[: e - s]
            ll[s:e], conv[s:e], iters[s:e] = a, b, i
            done[s:e] = True
            updates += float(i.sum()) * cell_actions
            if chunks is not None:
                seen.add(chunks.save(Chunk(betas_arr[idx // N], idx % N, a, b, i)))
            if bar is not None:
                bar.update(e - s)
        deadline = time.monotonic() + float(wait_timeout)
        while not done.all():  # the other processes' chunks
            n = _fill_from_store(chunks, (ll, conv, iters), done, seen, betas_arr)
            if bar is not None and n:
                bar.update(n)
            if done.all():
                break
            if time.monotonic() > deadline:
                raise TimeoutError(
                    f"sweep store {chunks.path!r}: {int((~done).sum())} rows of other processes "
                    f"are still missing after {wait_timeout:g} s; run the sweep again with "
                    f"processes=(0, 1) to compute them here"
                )
            time.sleep(0.2)
    finally:
        if own_bar:
            bar.close()
    assert done.all()

    post = _posterior.assemble_posterior(
        space, betas_arr, False, c, arrays, ll, conv, iters, log_prior, solve_seconds
    )
    marg = post.marginals()  # [B, D, K]
    ent = selection.normalized_entropy(marg)
    mean = marg @ space.values
    weights = selection.select_weights(marg, space.values, eps)  # [B, E, D]

    risk = length = None
    names: tuple[str, ...] = ()
    if tests is not None:
        risk, length, names = _plan_tests(mdp, weights, tests, dangerous, float(space.values.max()))

    stats = SweepStats(
        num_chunks=len(grid),
        chunk=chunk,
        computed_chunks=len(todo),
        loaded_rows=loaded,
        num_devices=len(devs),
        seconds=time.perf_counter() - t_start,
        solve_seconds=solve_seconds,
        cell_action_updates=updates,
        executed_updates=executed,
        estimate=est,
    )
    return SweepResult(post, betas_arr, eps, marg, ent, mean, weights, risk, length, names, stats)


# ----------------------------------------------------------------------------------------------
# planning on the selected weights (SPEC 7)


def _plan_tests(mdp: GridMDP, weights: np.ndarray, tests, dangerous: int, reference: float):
    """Risk and path length ``[B, E, T]`` of the planned path for every cell's weights; each
    distinct weight vector is planned once."""
    names = tuple(str(getattr(t, "name", f"test{k}")) for k, t in enumerate(tests))
    B, E, _ = weights.shape
    risk = np.empty((B, E, len(tests)))
    length = np.empty((B, E, len(tests)))
    cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
    for b in range(B):
        for e in range(E):
            w = weights[b, e]
            key = w.tobytes()
            if key not in cache:
                cache[key] = _evaluate(mdp, w, tests, int(dangerous), reference)
            risk[b, e], length[b, e] = cache[key]
    return risk, length, names


def _evaluate(mdp: GridMDP, w: np.ndarray, tests, dangerous: int, reference: float):
    """``(risk [T], path length [T])`` of the least-cost paths under weights ``w`` on the
    costmap ``cost = max(W) - w . phi + 1`` (SPEC 7): :func:`rabrl_jax.nav.costmap.costmap`,
    :func:`rabrl_jax.nav.planning.plan` and :mod:`rabrl_jax.nav.metrics`."""
    from rabrl_jax.nav import metrics
    from rabrl_jax.nav.costmap import costmap
    from rabrl_jax.nav.planning import plan

    cost = costmap(mdp, w, reference=reference)
    risk = np.empty(len(tests))
    length = np.empty(len(tests))
    for k, t in enumerate(tests):
        cells = plan(cost, tuple(t.start), tuple(t.goal))
        risk[k] = metrics.risk(cells, mdp.features_np, dangerous)
        length[k] = metrics.path_length(cells, mdp.resolution)
    return risk, length


# ----------------------------------------------------------------------------------------------
# ranges for the CLI


def parse_range(text: str, name: str = "range") -> np.ndarray:
    """``"a:b:n"`` (``n`` evenly spaced values from ``a`` to ``b``), ``"a,b,c"`` or ``"a"``.

    Raises:
      ValueError: on a malformed range.
    """
    s = str(text).strip()
    try:
        if ":" in s:
            parts = s.split(":")
            if len(parts) != 3:
                raise ValueError
            a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
            if n < 1:
                raise ValueError
            out = np.linspace(a, b, n)
        else:
            out = np.array([float(v) for v in s.split(",") if v.strip()], np.float64)
            if out.size == 0:
                raise ValueError
    except ValueError:
        raise ValueError(
            f"bad {name} {text!r}: use START:STOP:COUNT (e.g. 0.1:1.0:10) or a comma list"
        ) from None
    if not np.all(np.isfinite(out)):
        raise ValueError(f"bad {name} {text!r}: values must be finite")
    return np.round(out, 12)  # 0.30000000000000004 -> 0.3
