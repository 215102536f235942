"""More demonstrations for an exact posterior without solving again what was solved (§4).

Demonstrations are independent, so the log-likelihood of ``D ∪ D'`` is that of ``D`` plus
that of ``D'`` at every weight vector (3.3):

.. math:: \\log P(w | D, D') = \\sum_{\\xi \\in D} \\ell_w(\\xi) + \\sum_{\\xi \\in D'}
    \\ell_w(\\xi) + \\log P(w) - \\log Z.

The terms of ``D`` are the posterior's ``demo_log_likelihood``. A term of ``D'`` is
``ell_w(xi) = sum_t log pi_w(a_t | s_t) = sum_t Q_g(s_t, a_t) - V_g(s_t)`` (§2): it needs the
soft values ``V_g`` of its goal ``g`` under every ``w`` and nothing else (for deterministic
moves it is ``beta R_w(xi) - c |xi| - V_g(s_1)``, ``V_g(s_1)`` the log-partition of paths
from its start). :class:`SolveState` keeps, per solved goal, those values ``[B N', Hb, Wb]``
(on request), with the convergence flags and sweep counts of the solve; a demonstration
towards a kept goal then costs a gather of ``O(T A)`` values per weight vector, a
demonstration towards a new goal (or a goal whose values were not kept) one batched solve of
that goal. The assembly (normalisation, diagnostics, guards) is that of
:func:`rabrl_jax.engine.exact.assemble` on all demonstrations, so the result is the posterior
:func:`rabrl_jax.discrete_posterior` gives for ``D ∪ D'``.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import time

import jax
import jax.numpy as jnp
import numpy as np

from rabrl_jax.engine import exact, programs
from rabrl_jax.engine.budget import ExecutionSettings
from rabrl_jax.engine.mdp import (
    GridMDP,
    SolverOptions,
    SolveSpec,
    as_demo_list,
    bucket,
    demo_arrays,
    device_array,
    pad_demo_arrays,
    reward_map,
)
from rabrl_jax.engine.mdp.likelihood import demo_step_terms
from rabrl_jax.engine.mdp.solver import compiler_options

__all__ = [
    "KEEP_VALUES_BYTES",
    "SolveState",
    "check_update",
    "map_fingerprint",
    "prepare_update",
    "solve_state",
    "values_array",
]

KEEP_VALUES_BYTES = 256 << 20
"""``keep_values=None`` keeps a goal's values when they take at most this many bytes."""

_KEPT_CHUNK_BYTES = 64 << 20  # values gathered per call of the kept-goal pass


def map_fingerprint(mdp: GridMDP, st: SolveSpec) -> str:
    """A digest of what the likelihood depends on besides the reward: the map's features,
    obstacles, shape, dtype and moves, and the solver's static spec ``st``."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mdp.features_np, np.float64).tobytes())
    h.update(np.ascontiguousarray(mdp.passable_np, bool).tobytes())
    h.update(repr((mdp.shape, mdp.num_features, np.dtype(mdp.dtype).name, st)).encode())
    return h.hexdigest()


@dataclasses.dataclass(frozen=True, eq=False)
class SolveState:
    """What an exact posterior keeps of its solves so that more demonstrations can be added
    (:meth:`rabrl_jax.Posterior.update`).

    Rows are those of the solve, ``b * N' + n'`` (:class:`rabrl_jax.engine.exact.Problem`).

    Attributes:
      fingerprint: :func:`map_fingerprint` of the map and solver the posterior was fitted on.
      options: the :class:`SolverOptions` of the fit.
      goals: the ``G`` distinct goals, in the order of ``Diagnostics.goals``.
      conv: ``[B N', G]`` bool, converged.
      iters: ``[B N', G]`` value-iteration sweeps.
      values: ``G`` entries: ``[B N', Hb, Wb]`` the soft values of that goal (map dtype, on the
        bucketed map), or ``None`` where they were not kept.
    """

    fingerprint: str
    options: SolverOptions | None
    goals: tuple[tuple[int, int], ...]
    conv: np.ndarray
    iters: np.ndarray
    values: tuple[np.ndarray | None, ...]

    @property
    def kept_goals(self) -> tuple[tuple[int, int], ...]:
        """The goals whose values are kept."""
        return tuple(g for g, v in zip(self.goals, self.values, strict=True) if v is not None)

    @property
    def nbytes(self) -> int:
        """Host bytes of the kept values."""
        return int(sum(v.nbytes for v in self.values if v is not None))


def _goal_list(goals) -> tuple[tuple[int, int], ...]:
    return tuple((int(r), int(c)) for r, c in np.asarray(goals).reshape(-1, 2))


def values_array(p: exact.Problem, rows: int, num_goals: int | None = None) -> np.ndarray:
    """An empty ``[rows, G, Hb, Wb]`` array for :func:`exact.solve_batch`'s ``values_out``."""
    G = int(p.arrays.goals.shape[0]) if num_goals is None else int(num_goals)
    return np.empty((rows, G) + p.mdp.bucket_shape, p.mdp.dtype)


def solve_state(p: exact.Problem, batch: exact.Batch, options, values=None) -> SolveState:
    """The :class:`SolveState` of a solved problem, with the goals' values ``[n, G, Hb, Wb]``
    kept when given."""
    goals = _goal_list(p.arrays.goals)
    vals = (
        (None,) * len(goals)
        if values is None
        else tuple(np.ascontiguousarray(values[:, g]) for g in range(len(goals)))
    )
    return SolveState(
        map_fingerprint(p.mdp, p.st), options, goals, batch.conv.copy(), batch.iters.copy(), vals
    )


def _keep(keep_values, state: SolveState | None, rows: int, mdp: GridMDP) -> bool:
    if keep_values is not None:
        return bool(keep_values)
    if state is not None and state.goals:
        return all(v is not None for v in state.values)
    Hb, Wb = mdp.bucket_shape
    return rows * Hb * Wb * np.dtype(mdp.dtype).itemsize <= KEEP_VALUES_BYTES


def check_update(post, mdp, options, keep_values) -> SolveState | None:
    """The checks of :meth:`rabrl_jax.Posterior.update` that need no solve.

    Raises:
      TypeError: on a map that is not a :class:`GridMDP`.
      ValueError: on a map or solver other than the fit's, a space of another feature count,
        a posterior that does not record its solves, or a bad ``keep_values``.
    """
    if not isinstance(mdp, GridMDP):
        raise TypeError(f"mdp must be a GridMDP, got {type(mdp).__name__}")
    space = post.space
    if space.num_features != mdp.num_features:
        raise ValueError(
            f"the posterior's reward space has {space.num_features} features but the map has "
            f"{mdp.num_features}"
        )
    if keep_values is not None and not isinstance(keep_values, bool | np.bool_):
        raise ValueError(f"keep_values must be True, False or None, got {keep_values!r}")
    state = post.solves
    M = int(np.shape(post.demo_log_likelihood)[-1])
    if state is None:
        if M:
            raise ValueError(
                "this posterior does not record the solves of its demonstrations (it was not "
                "made by discrete_posterior or Posterior.update): fit it again with "
                "rabrl_jax.discrete_posterior on all demonstrations"
            )
        return None
    if options is not None and options != state.options:
        raise ValueError(
            f"options={options!r} differ from the solver options of the fit "
            f"({state.options!r}); leave options out to use the fit's"
        )
    if map_fingerprint(mdp, mdp.static(state.options)) != state.fingerprint:
        raise ValueError(
            "the map differs from the one this posterior was fitted on (features, obstacles, "
            "moves, dtype or solver): update a posterior only with demonstrations on its map"
        )
    return state


@functools.lru_cache(maxsize=16)
def _kept_fn(st: SolveSpec, platform: str):
    """``(thetas [n, D], values [n, Hb, Wb], c, cells, actions, step_mask, dyn)`` -> ``(ll
    [n, M], rounding [n, M])`` of every demonstration from one kept goal's values
    (:func:`demo_step_terms`; only the columns of the demonstrations towards that goal are
    theirs), compiled with the batched solve's XLA options
    (:func:`rabrl_jax.engine.mdp.compiler_options`). The program follows no goal count: one
    call per goal."""

    def fn(thetas, values, c, cells, actions, step_mask, dyn):
        def one(theta, vals):
            reward = reward_map(dyn.features, theta, c)
            return jax.vmap(lambda cl, a, m: demo_step_terms(vals, reward, cl, a, m, dyn, st))(
                cells, actions, step_mask
            )

        return jax.vmap(one)(thetas, values)

    return jax.jit(fn, compiler_options=dict(compiler_options(platform)) or None)


def _from_kept(p: exact.Problem, demos, state: SolveState, thetas) -> tuple[np.ndarray, ...]:
    """``(ll [n, m], rounding [n, m])`` of ``demos`` (all towards kept goals) at ``thetas``,
    one goal's values at a time."""
    arrays = demo_arrays(p.mdp, demos, on_device=False)  # sent once padded
    own = _goal_list(arrays.goals)
    padded, dyn = pad_demo_arrays(arrays), p.mdp.solve_dynamics
    spec, platform = p.mdp.solve_spec(p.st), p.devices[0].platform
    fn = _kept_fn(spec, platform)
    name = f"rabrl_jax.engine.update._kept_fn({spec!r}, {platform!r})"
    n, m = thetas.shape[0], len(demos)
    per_row = state.values[0][0].nbytes
    rows = bucket(max(1, min(n, _KEPT_CHUNK_BYTES // max(per_row, 1))))
    c = jnp.asarray(p.step_cost, p.mdp.dtype)
    paths = (padded.cells, padded.actions, padded.step_mask)
    which = np.asarray(arrays.goal_index)
    ll, rnd = np.empty((n, m)), np.empty((n, m))
    for s0 in range(0, n, rows):
        s1 = min(s0 + rows, n)
        idx = np.minimum(np.arange(s0, s0 + rows), s1 - 1)  # pad with a real row
        block = device_array(thetas[idx], p.mdp.dtype)  # sent once for every goal
        for gi, goal in enumerate(own):
            kept, cols = state.values[state.goals.index(goal)], np.flatnonzero(which == gi)
            args = (block, device_array(kept[idx]), c, *paths, dyn)
            out = programs.cached_call(fn, name, *args)  # read from disk with the cache on
            a, b = jax.device_get(out)
            ll[s0:s1, cols], rnd[s0:s1, cols] = a[: s1 - s0, cols], b[: s1 - s0, cols]
    return ll, rnd


def _solve_new(p, demos, thetas, keep: bool):
    """The batched solve of ``demos``' goals: :class:`exact.Batch` and the goals."""
    arrays = demo_arrays(p.mdp, demos, on_device=False)  # sent once padded
    goals = _goal_list(arrays.goals)
    values = values_array(p, thetas.shape[0], len(goals)) if keep else None
    batch = exact.solve_batch(
        p.mdp, arrays, thetas, p.step_cost, p.st, chunk=p.estimate.chunk, devices=p.devices,
        values_out=values,
    )  # fmt: skip
    return batch, goals, values


def prepare_update(post, mdp, demos, *, options, settings, keep_values, **overrides):
    """Everything :meth:`rabrl_jax.Posterior.update` needs, solved.

    Returns:
      ``(problem, ll, conv, iters, seconds, state, new)``: the problem over all
      demonstrations' goals (its log-prior the posterior's), full-space rows ``ll [B N, M]``,
      ``conv`` and ``iters`` ``[B N, G]``, the solve time, the new :class:`SolveState`, and
      ``(new demos, their reduced rows ll [B N', m], rounding [B N', m])`` for the precision
      check.

    Raises:
      TypeError, ValueError: as :func:`check_update` and :func:`exact.prepare`, before any
        solve.
    """
    state = check_update(post, mdp, options, keep_values)
    opts = state.options if state is not None else options
    demos = as_demo_list(demos)
    cfg = ExecutionSettings.make(settings, what="Posterior.update", **overrides)
    p = exact.prepare(
        mdp, demos, post.space, beta=post.beta, prior=post.log_prior, step_cost=post.step_cost,
        options=opts, settings=cfg, what="reward space",
    )  # fmt: skip
    p = p._replace(log_prior=np.asarray(post.log_prior))
    rows = p.estimate.num_rows
    keep = _keep(keep_values, state, rows, mdp)
    if state is None:
        state = SolveState(map_fingerprint(mdp, p.st), opts, (), np.zeros((rows, 0), bool),
                           np.zeros((rows, 0), np.int64), ())  # fmt: skip
    kept = set(state.kept_goals)
    at_kept = [i for i, d in enumerate(demos) if d.goal in kept]
    to_solve = [i for i, d in enumerate(demos) if d.goal not in kept]
    thetas = p.thetas(0, rows)
    t0 = time.perf_counter()
    ll, rnd = np.empty((rows, len(demos))), np.empty((rows, len(demos)))
    if at_kept:
        ll[:, at_kept], rnd[:, at_kept] = _from_kept(p, [demos[i] for i in at_kept], state, thetas)
    goals, conv, iters, values = list(state.goals), state.conv, state.iters, list(state.values)
    if to_solve:
        batch, solved, solved_values = _solve_new(p, [demos[i] for i in to_solve], thetas, keep)
        ll[:, to_solve], rnd[:, to_solve] = batch.ll, batch.rounding
        for j, g in enumerate(solved):
            v = None if solved_values is None else np.ascontiguousarray(solved_values[:, j])
            if g in goals:  # solved before, values not kept: same solve, same flags
                values[goals.index(g)] = v if keep else values[goals.index(g)]
                continue
            goals.append(g)
            conv = np.concatenate([conv, batch.conv[:, j : j + 1]], axis=1)
            iters = np.concatenate([iters, batch.iters[:, j : j + 1]], axis=1)
            values.append(v)
    seconds = time.perf_counter() - t0
    new_state = SolveState(state.fingerprint, opts, tuple(goals), conv, iters, tuple(values))
    B, N = p.betas.size, p.space.size
    old = np.reshape(post.demo_log_likelihood, (B * N, -1))
    ll_full, conv_full, iters_full = exact.expand(p, ll, conv, iters)
    p_all = p._replace(arrays=p.arrays._replace(goals=np.array(goals, np.int32).reshape(-1, 2)))
    ll_all = np.concatenate([old, ll_full], axis=1)
    return p_all, ll_all, conv_full, iters_full, seconds, new_state, (demos, ll, rnd)
