"""Running a sweep: solve every (beta, weight vector) row in chunks, resume from a store,
share the rows between processes, and assemble the posterior, marginals and weights.

The stages of :func:`sweep`: :func:`prepare` checks the inputs and makes the plan,
:func:`open_store` opens (or creates) the chunk store and loads its rows, :func:`solve_rows`
solves this process's missing chunks, :func:`wait_for_rows` collects the other processes'
chunks, and :func:`summarise` computes the posterior (§4), the marginals, entropies and
risk-averse weights (§5), and the planned risk of the test cases (§7).
"""

from __future__ import annotations

import dataclasses
import time
from typing import NamedTuple, Protocol

import jax
import numpy as np

from rabrl_jax.engine import exact, selection
from rabrl_jax.engine.budget import ExecutionSettings, check_processes
from rabrl_jax.engine.exact import Problem, Reduction
from rabrl_jax.engine.mdp import GridMDP, SolverOptions, SolveSpec
from rabrl_jax.engine.posterior import Posterior
from rabrl_jax.engine.reward_space import RewardSpace
from rabrl_jax.engine.sweep.result import SweepResult, SweepStats
from rabrl_jax.engine.sweep.store import (
    STALE_SECONDS,
    Chunk,
    ChunkStore,
    StoreMismatch,
    beta_bits,
    digest,
)
from rabrl_jax.engine.validation import check_epsilon

__all__ = [
    "Evaluator",
    "fill_from_store",
    "input_key",
    "sweep",
]


class Evaluator(Protocol):
    """What plans the test cases of a sweep on each cell's weights (§7), e.g.
    :class:`rabrl_jax.nav.evaluation.PathEvaluator`.

    Attributes:
      names: ``T`` names of the test cases.
    """

    names: tuple[str, ...]

    def __call__(self, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(risk [T], path length [T])`` of the paths planned with weights ``[D]``."""


# ----------------------------------------------------------------------------------------------
# the store


def input_key(
    mdp: GridMDP,
    arrays,
    space: RewardSpace,
    step_cost: float,
    st: SolveSpec,
    reduced: Reduction | None = None,
) -> dict:
    """``{name: digest}`` of every input the likelihood chunks depend on (the store's key).

    The betas are not in it: every stored row records its beta. When only the features the
    map holds are solved (``reduced`` with an index), the stored rows are rows of that
    smaller space, and the key names those features."""
    key = {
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
    if reduced is not None and reduced.reduced:
        key["solved features"] = digest(np.asarray(reduced.seen, np.int64))
    return key


class Rows(NamedTuple):
    """The solved rows of a sweep, flat over ``beta_index * N + vector`` (``R = B * N``).

    Attributes:
      ll: ``[R, M]`` per-demonstration log-likelihoods.
      conv: ``[R, G]`` converged.
      iters: ``[R, G]`` value-iteration sweeps.
      done: ``[R]`` which rows are filled.
      seen: names of the store's chunks already read.
    """

    ll: np.ndarray
    conv: np.ndarray
    iters: np.ndarray
    done: np.ndarray
    seen: set

    @classmethod
    def empty(cls, rows: int, num_demos: int, num_goals: int) -> Rows:
        return cls(
            np.empty((rows, num_demos), np.float64),
            np.empty((rows, num_goals), bool),
            np.zeros((rows, num_goals), np.int64),
            np.zeros(rows, bool),
            set(),
        )


def fill_from_store(store: ChunkStore, rows: Rows, betas: np.ndarray) -> int:
    """Copy the rows of every finished chunk of ``store`` not yet in ``rows.seen`` into
    ``rows`` where not yet ``done``; returns the number of rows newly filled. Chunks of any
    layout (another chunk size, other betas, another process) are used; rows of betas not in
    ``betas`` are ignored."""
    ll, conv, iters, done, seen = rows
    R, M = ll.shape
    G = conv.shape[1]
    N = R // betas.size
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


# ----------------------------------------------------------------------------------------------
# the stages


def open_store(path, p: Problem, rows: Rows, step_cost_given: bool) -> ChunkStore:
    """Open (or create) the chunk store for ``p`` at ``path`` and load its finished rows.

    Raises:
      ValueError: when ``path`` holds a store made with other inputs (naming them).
    """
    H, W = p.mdp.shape
    info = {
        "map": f"{H}x{W}, D={p.space.num_features}, {p.mdp.connectivity}-connected, "
        f"{p.mdp.dtype.name}",
        "betas": p.betas.tolist(),
        "values": p.space.values.tolist(),
        "num_demonstrations": int(p.arrays.cells.shape[0]),
        "num_goals": int(p.arrays.goals.shape[0]),
        "step_cost": p.step_cost,
        "rows": int(rows.done.size),
        "jax": jax.__version__,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    try:
        key = input_key(p.mdp, p.arrays, p.space, p.step_cost, p.st, p.reduced)
        store = ChunkStore(path, key, info)
    except StoreMismatch as e:
        old_c = e.info.get("step_cost")
        if not step_cost_given and e.different == ["step cost"] and old_c is not None:
            raise ValueError(
                f"{e} (the default step cost follows the largest beta: pass "
                f"step_cost={old_c!r} to reuse this store with these betas)"
            ) from None
        raise
    fill_from_store(store, rows, p.betas)
    return store


class Work(NamedTuple):
    """What :func:`solve_rows` did: chunks solved, seconds in value iteration, useful and
    executed cell-action updates (see :class:`SweepStats`), and rows another sweep sharing
    the store saved meanwhile."""

    chunks: int
    seconds: float
    updates: float
    executed: float
    filled: int = 0


REFRESH_SECONDS = 0.5
"""A sweep sharing its store without ``processes`` looks for the chunks the others have saved
at most this often (before a chunk; listing a large store takes time)."""


def solve_rows(p: Problem, rows: Rows, store: ChunkStore | None, bar) -> Work:
    """Solve this process's chunks (``k % count == index``) that are not yet done, saving each
    to ``store``; every chunk is padded to one shape so that JAX compiles once.

    Without ``processes`` a store may still be shared (the same sweep started twice or more):
    this sweep then takes the chunks in reverse unless it holds the store's forward token,
    skips those the others saved meanwhile and leaves those they are solving to them
    (:mod:`~rabrl_jax.engine.sweep.store`)."""
    index, count = p.processes
    total = rows.done.size
    grid = [(s, min(s + p.estimate.chunk, total)) for s in range(0, total, p.estimate.chunk)]
    todo = [(s, e) for k, (s, e) in enumerate(grid) if k % count == index]
    todo = [(s, e) for s, e in todo if not rows.done[s:e].all()]
    if store is None or count > 1 or not todo:
        return _solve_chunks(p, rows, store, bar, todo, refresh=False)
    forward = store.take_forward()
    try:
        return _solve_chunks(p, rows, store, bar, todo if forward else todo[::-1], refresh=True)
    finally:
        store.release_forward()  # or the token of a sweep of this host that is gone


def _solve_chunks(p: Problem, rows: Rows, store, bar, todo, *, refresh: bool) -> Work:
    """:func:`solve_rows` on the chunks ``todo`` in that order; ``refresh``: the store is
    shared, so look in it for chunks other sweeps saved meanwhile (at most every
    :data:`REFRESH_SECONDS`), claim each chunk before solving it, and leave those another
    sweep has claimed for the end, then wait for them (:mod:`~rabrl_jax.engine.sweep.store`)."""
    work = [0.0, 0.0, 0.0]  # seconds, updates, executed
    solved = filled = 0
    looked = time.monotonic()

    def look() -> None:  # the chunks other sweeps saved meanwhile
        nonlocal looked, filled
        n = fill_from_store(store, rows, p.betas)
        looked, filled = time.monotonic(), filled + n
        if bar is not None and n:
            bar.update(n)

    left = list(todo)
    while left:
        later = []
        for s, e in left:
            if refresh and time.monotonic() - looked >= REFRESH_SECONDS:
                look()
            if rows.done[s:e].all():  # saved by another sweep sharing the store
                continue
            name = None
            if refresh:  # the store is shared: claim the chunk first
                name = store.chunk_name(_chunk_rows(p, s, e))
                if not store.claim(name, _stale_claim(work[0], solved)):
                    later.append((s, e))  # another sweep is solving it
                    continue
                if name not in rows.seen and store.saved(name):
                    # saved and released by another sweep since this one looked
                    store.release(name)
                    look()
                    continue
            try:
                for k, x in enumerate(_solve_one(p, rows, store, s, e)):
                    work[k] += x
            finally:
                if name is not None:
                    store.release(name)
            solved += 1
            if bar is not None:
                bar.update(e - s)
        if later:
            time.sleep(0.2)
            looked = 0.0  # look again before the next chunk
        left = later
    return Work(solved, *work, filled)


def _chunk_rows(p: Problem, s: int, e: int) -> Chunk:
    """The rows ``s:e`` as a :class:`Chunk` without results (enough for its name)."""
    idx = np.arange(s, e)
    N = p.reduced.space.size
    return Chunk(p.betas[idx // N], idx % N, None, None, None)


def _stale_claim(seconds: float, solved: int) -> float:
    """Age after which another host's claim is taken as left by a killed sweep: ten times
    this sweep's mean seconds per chunk, at least :data:`~.store.STALE_SECONDS`."""
    return max(STALE_SECONDS, 10.0 * seconds / max(solved, 1))


def _solve_one(p: Problem, rows: Rows, store, s: int, e: int) -> tuple[float, float, float]:
    """Solve the rows ``s:e`` as one chunk padded to the sweep's chunk shape (so that JAX
    compiles once), fill them in ``rows`` and save them to ``store``; returns ``(seconds,
    useful updates, executed updates)``."""
    chunk, ndev = p.estimate.chunk, len(p.devices)
    G = int(p.arrays.goals.shape[0])
    H, W = p.mdp.shape
    cell_actions = H * W * p.mdp.num_actions
    block = np.empty((chunk, p.space.num_features), np.float64)  # one shape for all chunks:
    block[: e - s] = p.thetas(s, e)
    block[e - s :] = block[e - s - 1]  # pad with a real row (converges like it)
    t0 = time.perf_counter()
    batch = exact.solve_batch(
        p.mdp, p.arrays, block, p.step_cost, p.st, chunk=chunk, devices=p.devices
    )
    a, b, i = batch.ll, batch.conv, batch.iters
    seconds = time.perf_counter() - t0
    slowest = i.reshape(ndev, chunk // ndev, G).max(axis=1)  # [devices, G]
    executed = float(slowest.sum()) * (chunk // ndev) * cell_actions
    a, b, i = a[: e - s], b[: e - s], i[: e - s]
    rows.ll[s:e], rows.conv[s:e], rows.iters[s:e] = a, b, i
    rows.done[s:e] = True
    if store is not None:
        done = dataclasses.replace(_chunk_rows(p, s, e), log_likelihood=a, converged=b, iters=i)
        rows.seen.add(store.save(done))
    return seconds, float(i.sum()) * cell_actions, executed


def wait_for_rows(p: Problem, rows: Rows, store: ChunkStore | None, bar, timeout: float) -> None:
    """Poll ``store`` until the other processes' chunks fill every row.

    Raises:
      TimeoutError: after ``timeout`` seconds with rows still missing.
    """
    deadline = time.monotonic() + float(timeout)
    while not rows.done.all():
        n = fill_from_store(store, rows, p.betas)
        if bar is not None and n:
            bar.update(n)
        if rows.done.all():
            break
        if time.monotonic() > deadline:
            raise TimeoutError(
                f"sweep store {store.path!r}: {int((~rows.done).sum())} rows of other processes "
                f"are still missing after {timeout:g} s; run the sweep again with "
                f"processes=(0, 1) to compute them here"
            )
        time.sleep(0.2)


def check_evaluate(evaluate) -> None:
    """Refuse, before any solve, an ``evaluate`` that is not an :class:`Evaluator` (a plain
    function has no ``names``: the sweep solved everything, then failed with an
    AttributeError)."""
    if evaluate is None:
        return
    names = getattr(evaluate, "names", None)
    if not callable(evaluate) or names is None or isinstance(names, str):
        raise ValueError(
            "evaluate must be callable with weights [D] -> (risk [T], path length [T]) and have "
            "names (T test names), e.g. rabrl_jax.PathEvaluator(mdp, scenario.tests, "
            f"dangerous); got {type(evaluate).__name__}"
        )


def _check_evaluated(got, T: int) -> None:
    """``evaluate``'s answer is ``(risk [T], length [T])`` (a scalar pair was broadcast over
    every test, silently)."""
    pair = isinstance(got, tuple | list) and len(got) == 2
    if not pair or any(np.shape(x) != (T,) for x in got):
        shapes = [np.shape(x) for x in got] if isinstance(got, tuple | list) else type(got).__name__
        raise ValueError(
            f"evaluate must return (risk [T], path length [T]) with T = {T} (its names), got "
            f"{shapes}"
        )


def evaluate_cells(weights: np.ndarray, evaluate: Evaluator):
    """Risk and path length ``[B, E, T]`` of the planned paths for every cell's weights
    ``[B, E, D]``; each distinct weight vector is planned once."""
    B, E, _ = weights.shape
    T = len(evaluate.names)
    risk = np.empty((B, E, T))
    length = np.empty((B, E, T))
    cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
    for b in range(B):
        for e in range(E):
            w = weights[b, e]
            key = w.tobytes()
            if key not in cache:
                got = evaluate(w)
                _check_evaluated(got, T)
                cache[key] = got
            risk[b, e], length[b, e] = cache[key]
    return risk, length


def summarise(
    p: Problem, eps: np.ndarray, rows: Rows, solve_seconds: float, evaluate: Evaluator | None
):
    """The posterior ``[B, N]`` (§4), marginals, entropies, means and risk-averse weights
    (§5) for the epsilons ``eps [E]``, and the planned risk and length of the tests (§7), as
    a :class:`SweepResult` without its stats."""
    ll, conv, iters = exact.expand(p, rows.ll, rows.conv, rows.iters)
    assembled = exact.assemble(p, ll, conv, iters, solve_seconds, stacklevel=4)
    post = Posterior.from_assembled(p._replace(scalar=False), assembled)
    marg = post.marginals()  # [B, D, K]
    ent = selection.normalized_entropy(marg)
    mean = marg @ p.space.values
    weights = selection.select_weights(marg, p.space.values, eps)  # [B, E, D]
    risk = length = None
    names: tuple[str, ...] = ()
    if evaluate is not None:
        risk, length = evaluate_cells(weights, evaluate)
        names = tuple(evaluate.names)
    return SweepResult(post, p.betas, eps, marg, ent, mean, weights, risk, length, names, None)


def _progress_bar(progress, total: int, loaded: int):
    """``(bar, owned)``: a tqdm bar for ``progress=True``, the caller's object otherwise."""
    if progress is True:
        from tqdm.auto import tqdm

        return tqdm(total=total, initial=loaded, unit="w", desc="sweep", smoothing=0.1), True
    if progress:
        progress.update(loaded)
        return progress, False
    return None, False


# ----------------------------------------------------------------------------------------------
# the sweep


def sweep(
    mdp: GridMDP,
    demos,
    space: RewardSpace,
    *,
    betas,
    epsilons,
    prior=None,
    step_cost: float | None = None,
    options: SolverOptions | None = None,
    store=None,
    evaluate: Evaluator | None = None,
    settings: ExecutionSettings | None = None,
    **overrides,
) -> SweepResult:
    """A ``beta x epsilon`` sweep over the whole discrete reward space (§4-5, 7).

    Every beta is solved in one batched pass over the ``[B * N]`` axis (chunked, split over
    devices, optionally stored); the epsilons reuse the posterior.

    Args:
      mdp: the grid.
      demos: a :class:`Demonstration` or a sequence of them.
      space: the :class:`RewardSpace` (``N = |W|^D`` vectors).
      betas: ``[B]`` demonstrator confidences ``>= 0`` (a scalar is one beta).
      epsilons: ``[E]`` acceptable risks in ``[0, 1]``.
      step_cost: ``c``; ``None`` uses :func:`rabrl_jax.default_step_cost` for the largest beta.
      store: a directory for the resumable chunk store, or ``None``.
      evaluate: plans the test cases on each cell's weights and gives ``(risk [T], path length
        [T])``, e.g. ``rabrl_jax.nav.evaluation.PathEvaluator(mdp, scenario.tests, dangerous,
        reference=max(W))``; ``None`` for no tests.
      prior: a prior from :mod:`rabrl_jax.engine.priors` or a log-prior array ``[N]``;
        ``None`` (default) is :func:`rabrl_jax.priors.modified_uniform`.
      options: :class:`SolverOptions`.
      settings: :class:`rabrl_jax.ExecutionSettings`: devices, memory budget, chunk size,
        guard rails (``max_seconds``, default 1 hour), processes, progress (none of them
        changes the result).
      **overrides: fields of :class:`rabrl_jax.ExecutionSettings` to replace, e.g. ``devices=2,
        memory_budget=2**30, max_seconds=600, processes=(i, n), progress=True``.

    Returns:
      :class:`SweepResult`.

    Raises:
      ValueError: on bad input, a sweep that does not fit (with the estimate and what would fit),
        a store made with other inputs, or the errors of :func:`rabrl_jax.discrete_posterior`.
      TypeError: on an unknown setting.
    """
    t_start = time.perf_counter()
    cfg = ExecutionSettings.make(settings, what="sweep", **overrides)
    eps, _ = check_epsilon(epsilons)
    check_evaluate(evaluate)
    if check_processes(cfg.processes)[1] > 1 and store is None:
        raise ValueError("a sweep shared by several processes needs a store on a shared disk")
    p = exact.prepare(
        mdp, demos, space, beta=betas, prior=prior, step_cost=step_cost, options=options,
        settings=cfg, what="sweep",
    )  # fmt: skip
    M, G = int(p.arrays.cells.shape[0]), int(p.arrays.goals.shape[0])
    rows = Rows.empty(p.estimate.num_rows, M, G)
    chunks = None if store is None else open_store(store, p, rows, step_cost is not None)
    loaded = int(rows.done.sum())
    bar, own_bar = _progress_bar(cfg.progress, rows.done.size, loaded)
    try:
        work = solve_rows(p, rows, chunks, bar)
        wait_for_rows(p, rows, chunks, bar, cfg.wait_timeout)
    finally:
        if own_bar:
            bar.close()
    result = summarise(p, eps, rows, work.seconds, evaluate)
    stats = SweepStats(
        num_chunks=p.estimate.num_chunks,
        chunk=p.estimate.chunk,
        computed_chunks=work.chunks,
        loaded_rows=loaded + work.filled,
        num_devices=len(p.devices),
        seconds=time.perf_counter() - t_start,
        solve_seconds=work.seconds,
        cell_action_updates=work.updates,
        executed_updates=work.executed,
        estimate=p.estimate,
    )
    return dataclasses.replace(result, stats=stats)
