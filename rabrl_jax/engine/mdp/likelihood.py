"""Demonstrations as arrays, the log-likelihood and its adjoint gradient (§2)."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from rabrl_jax.engine.demonstrations import Demonstration
from rabrl_jax.engine.mdp.bellman import action_values, logsumexp_list
from rabrl_jax.engine.mdp.forward import forward_visitation, log_policy
from rabrl_jax.engine.mdp.grid import (
    GridMDP,
    bounded_memo,
    bucket,
    device_arrays,
    goal_masks,
)
from rabrl_jax.engine.mdp.solver import soft_value_iteration
from rabrl_jax.engine.mdp.spec import NEG, REACH, Dynamics, SolveSpec, ValueResult


class DemoArrays(NamedTuple):
    """Demonstrations padded to a common length (a pytree).

    Attributes:
      cells: ``[M, T, 2]`` int32 cells (padded with the goal).
      actions: ``[M, T-1]`` int32 move indices (padded with 0).
      step_mask: ``[M, T-1]`` bool, true on real steps.
      goal_index: ``[M]`` int32 index into ``goals``.
      goals: ``[G, 2]`` int32 distinct goals.
    """

    cells: jax.Array
    actions: jax.Array
    step_mask: jax.Array
    goal_index: jax.Array
    goals: jax.Array


def as_demo_list(demos) -> list[Demonstration]:
    """Accept one :class:`Demonstration`, a sequence of them, or ``[T, 2]`` cell arrays; one
    demonstration's cells given alone (a ``[T, 2]`` array or a list of ``(row, col)`` pairs:
    no demonstration is a pair of numbers) are that one demonstration."""
    if isinstance(demos, Demonstration):
        return [demos]
    if isinstance(demos, np.ndarray) and demos.ndim == 2:
        return [Demonstration(demos)]
    if _cell_pairs(demos):
        return [Demonstration(demos)]
    out = [d if isinstance(d, Demonstration) else Demonstration(d) for d in demos]
    if not out:
        raise ValueError("no demonstrations given")
    return out


def _cell_pairs(demos) -> bool:
    """Whether ``demos`` is a non-empty list or tuple of ``(row, col)`` number pairs."""
    if not isinstance(demos, list | tuple) or not demos:
        return False
    return all(
        isinstance(c, list | tuple | np.ndarray)
        and len(c) == 2
        and all(isinstance(v, int | float | np.integer | np.floating) for v in c)
        for c in demos
    )


def demo_arrays(mdp: GridMDP, demos, *, on_device: bool = True) -> DemoArrays:
    """Validate demonstrations against ``mdp`` and pack them (one goal slot per distinct goal):
    device arrays, or host (numpy) arrays with ``on_device=False`` (for
    :func:`pad_demo_arrays`, which transfers them once padded)."""
    demos = as_demo_list(demos)
    for i, d in enumerate(demos):
        mdp.validate(d, i)
    goals: list[tuple[int, int]] = []
    for d in demos:
        if d.goal not in goals:
            goals.append(d.goal)
    T = max(len(d) for d in demos)
    M = len(demos)
    cells = np.zeros((M, T, 2), np.int32)
    actions = np.zeros((M, T - 1), np.int32)
    mask = np.zeros((M, T - 1), bool)
    for i, d in enumerate(demos):
        n = len(d)
        cells[i, :n] = d.cells
        cells[i, n:] = d.cells[-1]
        actions[i, : n - 1] = mdp.demo_actions(d)
        mask[i, : n - 1] = True
    gi = np.array([goals.index(d.goal) for d in demos], np.int32)
    host = (cells, actions, mask, gi, np.array(goals, np.int32).reshape(-1, 2))
    return DemoArrays(*(device_arrays(*host) if on_device else host))


def demo_count_bucket(m: int) -> int:
    """Demonstration slots for ``m`` demonstrations: a power of two, at least 8 (a padded slot
    costs a few gathers, not a solve: the steady 32x32 posterior took the same time with 4
    and 8 slots), so that an active-learning loop's first eight demonstrations share one."""
    return max(8, 1 << (max(int(m), 1) - 1).bit_length())


DEMO_LENGTH_FLOOR = 64
"""Demonstrations of up to this many cells share a padded length (:func:`demo_length_bucket`)."""


def demo_length_bucket(n: int) -> int:
    """Padded length (cells) for demonstrations of at most ``n`` cells: ``bucket(n)``, and at
    least :data:`DEMO_LENGTH_FLOOR`, so that the demonstrations of an active-learning loop or a
    planner's session, of all lengths up to the floor, share compiled programs (a padded step
    costs a few gathers per weight vector, not a sweep)."""
    return max(bucket(n), DEMO_LENGTH_FLOOR)


def pad_demo_arrays(arrays: DemoArrays, goal_slots=bucket) -> DemoArrays:
    """``arrays`` padded to bucketed shapes, so that nearby demonstration sets share compiled
    programs: the length ``T`` to :func:`demo_length_bucket` (steps masked out), the
    demonstrations to :func:`demo_count_bucket` slots (every step masked out, at the first
    goal: log-likelihood 0) and the goals to ``goal_slots(G)`` slots (default ``bucket(G)``;
    copies of the first goal, which no demonstration uses). Results for the first ``M``
    demonstrations and ``G`` goals are those of ``arrays``; the rest is to be cropped.
    ``arrays`` may be host arrays (:func:`demo_arrays` with ``on_device=False``); the result
    is on the device (one transfer)."""
    if any(isinstance(x, jax.core.Tracer) for x in arrays):  # built inside a trace: as is
        return arrays
    if any(isinstance(x, jax.Array) for x in arrays):
        return _pad(arrays, goal_slots)
    key = tuple((x.shape, x.dtype.str, x.tobytes()) for x in map(np.asarray, arrays))
    key += (goal_slots(arrays.goals.shape[0]),)
    # the same demonstrations again: already on the device
    return bounded_memo(_PADDED, key, PADDED_MEMO, lambda: _pad(arrays, goal_slots))


PADDED_MEMO = 8
"""Host demonstration sets whose padded device arrays :func:`pad_demo_arrays` keeps."""

_PADDED: dict = {}


def _pad(arrays: DemoArrays, goal_slots=bucket) -> DemoArrays:
    """:func:`pad_demo_arrays` without the memo."""
    cells, actions, mask, gi, goals = (np.asarray(x) for x in arrays)
    M, T, _ = cells.shape
    G = goals.shape[0]
    Mb, Tb, Gb = demo_count_bucket(M), demo_length_bucket(T), goal_slots(G)
    if (Mb, Tb, Gb) == (M, T, G):
        if all(isinstance(x, jax.Array) for x in arrays):
            return arrays
        return DemoArrays(*device_arrays(cells, actions, mask, gi, goals))
    out_cells = np.broadcast_to(goals[0], (Mb, Tb, 2)).copy()
    out_cells[:M, :T] = cells
    out_cells[:M, T:] = cells[:, -1:]
    out_actions = np.zeros((Mb, Tb - 1), np.int32)
    out_actions[:M, : T - 1] = actions
    out_mask = np.zeros((Mb, Tb - 1), bool)
    out_mask[:M, : T - 1] = mask
    out_gi = np.zeros(Mb, np.int32)
    out_gi[:M] = gi
    out_goals = np.broadcast_to(goals[0], (Gb, 2)).copy()
    out_goals[:G] = goals
    return DemoArrays(*device_arrays(out_cells, out_actions, out_mask, out_gi, out_goals))


def pairwise_sum(x):
    """``sum(x)`` of a ``[T]`` array in a fixed order: zero-padded to a power of two and halved
    by element-wise adds. A reduction's order (hence its last bits) may follow the shape of the
    batch XLA compiles it in; element-wise adds are the same in any batch, so a demonstration's
    log-likelihood is the same to the last bit in every sub-batch, chunk and reduced space, and
    for every padded length (trailing zeros only add zeros to the tree's first half)."""
    n = x.shape[-1]
    size = 1 << max(n - 1, 0).bit_length()
    x = jnp.pad(x, [(0, 0)] * (x.ndim - 1) + [(0, size - n)])
    while x.shape[-1] > 1:
        half = x.shape[-1] // 2
        x = x[..., :half] + x[..., half:]
    return x[..., 0]


def demo_step_terms(values, reward, cells, actions, mask, dyn: Dynamics, st: SolveSpec, goal=None):
    """Per-demonstration ``sum_t log pi(a_t | s_t)`` from a goal's values (§2), and its
    rounding error estimate ``eps * (T - 1) * max_t |V(s_t)|`` (§2, "Precision": each
    step's term is a small difference of values of magnitude ``|V|``).

    Q is evaluated only at the demonstration's cells (a gather of the ``A`` neighbour values),
    so the cost is ``O(T A)`` on top of value iteration. Returns ``-inf`` when a visited cell
    cannot reach the goal. The lookups (the steps' neighbour values, ``NEG`` off the map, the
    path's values and the steps' rewards) are one gather from the flattened values and
    rewards with unsigned flat indices (in range by construction: cells are validated,
    neighbours off the map are clipped onto it and masked), which compiles to a fraction of
    the program that row/column indexing (index normalisation, index concatenation, a gather
    per lookup) does, and reads only the cells it needs (no padded copy of the map). Without
    slip the chosen move leads to the path's next cell, so its Q is ``r(s_t) + gamma
    V(s_{t+1})`` from the path's values, with no selection among the moves.

    Args:
      values: ``[H, W]`` the goal's values, or ``[G, H, W]`` every goal's with ``goal`` the
        demonstration's index among them (looked up in the same gather: no copy of the
        goal's map per demonstration).
    """
    H, W = values.shape[-2:]
    vf = values.reshape(-1)  # [(G) H W]
    base = 0 if goal is None else goal * (H * W)
    table = jnp.concatenate([vf, reward.reshape(-1)])
    return table_step_terms(table, base, vf.size, (H, W), cells, actions, mask, dyn, st)


def table_step_terms(table, value_base, reward_base, shape, cells, actions, mask, dyn, st):
    """:func:`demo_step_terms` from one flat table that holds the goal's values ``[H, W]`` from
    ``value_base`` on and the rewards ``[H, W]`` from ``reward_base`` on (row-major), so that
    many vectors' and goals' terms gather from one table (no copy per vector).

    Args:
      table: ``[K]`` flat values and rewards.
      value_base: int (scalar), the goal's values' first index in ``table``.
      reward_base: int (scalar), the rewards' first index in ``table``.
      shape: ``(H, W)`` of the map.
    """
    H, W = shape
    rows, cols = cells[:, 0], cells[:, 1]
    T, A = cells.shape[0], len(st.offsets)
    dr = jnp.asarray([o[0] for o in st.offsets], rows.dtype)[:, None]
    dc = jnp.asarray([o[1] for o in st.offsets], rows.dtype)[:, None]
    nr, nc = rows[None, :-1] + dr, cols[None, :-1] + dc  # [A, T-1] the steps' neighbours
    inside = (nr >= 0) & (nr < H) & (nc >= 0) & (nc < W)
    near = value_base + jnp.clip(nr, 0, H - 1) * W + jnp.clip(nc, 0, W - 1)
    flat = (rows * W + cols)[:-1]  # [T-1] the steps' cells in the map
    # one gather from [values, rewards]: the steps' neighbour values [A, T-1] (NEG off the
    # map), the path's values [T] and the steps' rewards [T-1]
    index = jnp.concatenate([near.reshape(-1), value_base + rows * W + cols, flat + reward_base])
    got = table[index.astype(jnp.uint32)]
    vn = [jnp.where(inside[a], got[a * (T - 1) : (a + 1) * (T - 1)], NEG) for a in range(A)]
    on_path = got[A * (T - 1) : A * (T - 1) + T]  # V(s_t)
    r_s = got[A * (T - 1) + T :]
    flat = flat.astype(jnp.uint32)
    sub = Dynamics(
        features=None,
        passable=None,
        available=dyn.available.reshape(dyn.available.shape[0], -1)[:, flat],
        num_available=dyn.num_available.reshape(-1)[flat],
    )
    q = action_values(vn, r_s, sub, st)
    lse = logsumexp_list(q)
    if st.slip == 0.0:  # the chosen move leads to the path's next cell: Q from V(s_{t+1})
        qa = action_values([on_path[1:]], r_s, sub, st)[0]
    else:
        qa = q[-1]
        for a in range(len(q) - 2, -1, -1):  # q[actions[t]][t], by selects
            qa = jnp.where(actions == a, q[a], qa)
    terms = jnp.where(mask, qa - lse, 0.0)
    reach = jnp.all(on_path > REACH)
    steps = jnp.sum(mask).astype(table.dtype)
    big = jnp.max(jnp.where(on_path > REACH, jnp.abs(on_path), 0.0))
    rounding = jnp.finfo(table.dtype).eps * steps * big
    return jnp.where(reach, pairwise_sum(terms), -jnp.inf), rounding


class LikelihoodResult(NamedTuple):
    """Per-demonstration log-likelihood and solver diagnostics for one reward map.

    Attributes:
      log_likelihood: ``[M]`` per demonstration.
      converged: ``[G]`` bool per distinct goal.
      num_iters: ``[G]`` soft sweeps per goal.
      rounding: ``[M]`` estimated rounding error of each log-likelihood (absolute).
      values: ``[G, H, W]`` the soft values per goal (a warm start for a nearby reward).
      error: ``[G]`` estimated remaining relative error of the values.
    """

    log_likelihood: jax.Array
    converged: jax.Array
    num_iters: jax.Array
    rounding: jax.Array
    values: jax.Array
    error: jax.Array


def solve_all_goals(reward, demos: DemoArrays, dyn: Dynamics, st: SolveSpec, init=None, reach=None):
    """Soft values for every distinct goal; ``init`` ``[G, H, W]`` is an optional warm start,
    ``reach`` the goals' optional breadth-first searches (``[G]``-stacked, as
    :func:`~rabrl_jax.engine.mdp.solver.goal_reach_host` returns them)."""
    masks = goal_masks(demos.goals, reward.shape)
    if init is None and reach is None:
        vals = jax.vmap(lambda m: soft_value_iteration(reward, m, dyn, st))(masks)
    elif reach is None:
        vals = jax.vmap(lambda m, v: soft_value_iteration(reward, m, dyn, st, v))(masks, init)
    elif init is None:
        vals = jax.vmap(lambda m, r: soft_value_iteration(reward, m, dyn, st, reach=r))(
            masks, tuple(reach)
        )
    else:
        vals = jax.vmap(lambda m, v, r: soft_value_iteration(reward, m, dyn, st, v, r))(
            masks, init, tuple(reach)
        )
    return vals, masks


def ll_from_values(vals: ValueResult, reward, demos: DemoArrays, dyn, st):
    per_demo, rounding = jax.vmap(
        lambda c, a, m, g: demo_step_terms(vals.values, reward, c, a, m, dyn, st, g)
    )(demos.cells, demos.actions, demos.step_mask, demos.goal_index)
    return LikelihoodResult(
        per_demo, vals.converged, vals.num_iters, rounding, vals.values, vals.error
    )


def demo_log_likelihood_plain(
    reward, demos: DemoArrays, dyn: Dynamics, st: SolveSpec, init=None, reach=None
) -> LikelihoodResult:
    """:class:`LikelihoodResult` for one reward map (no custom gradient: the hot path).
    ``init`` ``[G, H, W]``: optional warm start (§11.4); ``reach``: the goals' optional
    breadth-first searches (:func:`solve_all_goals`)."""
    vals, _ = solve_all_goals(reward, demos, dyn, st, init, reach)
    return ll_from_values(vals, reward, demos, dyn, st)


def batch_log_likelihood(
    rewards, demos: DemoArrays, dyn: Dynamics, st: SolveSpec, reach=None
) -> LikelihoodResult:
    """:func:`demo_log_likelihood_plain` of ``n`` reward maps ``[n, H, W]`` at once: a
    :class:`LikelihoodResult` whose fields have a leading ``[n]`` axis. The ``n G`` (reward,
    goal) value iterations run under one ``vmap`` over a flat axis instead of a ``vmap`` over
    the rewards around one over the goals: the same operations on the same ``[n, G, H, W]``
    arrays (the same numbers), but JAX batches the solver's while-loops once instead of twice,
    which halves the time to trace them.

    Args:
      rewards: ``[n, H, W]``.
      reach: the goals' optional breadth-first searches (:func:`solve_all_goals`).
    """
    n, shape = rewards.shape[0], rewards.shape[1:]
    masks = goal_masks(demos.goals, shape)
    G = masks.shape[0]

    def pairs(x):  # [G, ...] per goal -> [n G, ...], goal-minor (row i g = vector i, goal g)
        return jnp.tile(x, (n,) + (1,) * (x.ndim - 1))

    flat_r = jnp.repeat(rewards, G, axis=0)
    if reach is None:
        vals = jax.vmap(lambda r, m: soft_value_iteration(r, m, dyn, st))(flat_r, pairs(masks))
    else:
        vals = jax.vmap(lambda r, m, c: soft_value_iteration(r, m, dyn, st, reach=c))(
            flat_r, pairs(masks), tuple(pairs(jnp.asarray(x)) for x in reach)
        )
    vals = ValueResult(*(x.reshape((n, G) + x.shape[1:]) for x in vals))
    return jax.vmap(lambda v, r: ll_from_values(v, r, demos, dyn, st))(vals, rewards)


def adjoint_init(demos: DemoArrays, cot, shape, dyn: Dynamics, st: SolveSpec):
    """Per goal: direct counts ``sum_t e_{s_t}`` and the signed measure
    ``mu = sum_t (gamma T(. | s_t, a_t) - e_{s_t})`` weighted by each demo's cotangent."""
    H, W = shape
    G = demos.goals.shape[0]
    dtype = cot.dtype
    M, T1 = demos.actions.shape
    rows = demos.cells[:, :-1, 0]
    cols = demos.cells[:, :-1, 1]
    w = jnp.where(demos.step_mask, cot[:, None], 0.0).astype(dtype)  # [M, T-1]
    gidx = jnp.broadcast_to(demos.goal_index[:, None], (M, T1))
    counts = jnp.zeros((H, W), dtype).at[rows, cols].add(w)
    mu = jnp.zeros((G, H, W), dtype).at[gidx, rows, cols].add(-w)
    offs = jnp.asarray(st.offsets, jnp.int32)
    if st.slip == 0.0:
        nxt = demos.cells[:, 1:]
        mu = mu.at[gidx, nxt[..., 0], nxt[..., 1]].add(st.discount * w)
    else:
        n = dyn.num_available[rows, cols].astype(dtype)
        many = n > 1.5
        p_other = jnp.where(many, st.slip / jnp.maximum(n - 1.0, 1.0), 0.0)
        p_self = jnp.where(many, 1.0 - st.slip, 1.0)
        for b in range(len(st.offsets)):
            avail = dyn.available[b, rows, cols]
            pb = jnp.where(demos.actions == b, p_self, p_other) * avail
            tr = jnp.clip(rows + offs[b, 0], 0, H - 1)
            tc = jnp.clip(cols + offs[b, 1], 0, W - 1)
            mu = mu.at[gidx, tr, tc].add(st.discount * w * pb)
    return counts, mu


def _spec(st_holder, tol) -> SolveSpec:
    """The holder's spec, with the tolerance ``tol`` when it is an argument (not ``None``)."""
    return st_holder.st if tol is None else st_holder.st._replace(tol=tol)


@jax.custom_vjp
def _ll_custom(reward, init, tol, demos, dyn, st_holder):
    return demo_log_likelihood_plain(reward, demos, dyn, _spec(st_holder, tol), init)


def _ll_fwd(reward, init, tol, demos, dyn, st_holder):
    st = _spec(st_holder, tol)
    vals, masks = solve_all_goals(reward, demos, dyn, st, init)
    res = ll_from_values(vals, reward, demos, dyn, st)
    return res, (reward, init, tol, vals.values, masks, demos, dyn, st_holder)


def _zeros_like_tree(tree):
    return jax.tree_util.tree_map(
        lambda x: (
            np.zeros(x.shape, jax.dtypes.float0)
            if not jnp.issubdtype(x.dtype, jnp.floating)
            else jnp.zeros_like(x)
        ),
        tree,
    )


def _ll_bwd(res, cots):
    reward, init, tol, values, masks, demos, dyn, st_holder = res
    cot = cots.log_likelihood  # the other outputs are diagnostics and a warm start
    st = _spec(st_holder, tol)
    counts, mu = adjoint_init(demos, cot, reward.shape, dyn, st)

    def one_goal(v, m, mu0):
        lp = log_policy(v, reward, dyn, st)
        return forward_visitation(lp, mu0, m, dyn, st)[0]

    visit = jax.vmap(one_goal)(values, masks, mu)
    grad = counts + jnp.sum(visit, axis=0)
    zeros = _zeros_like_tree((init, tol, demos, dyn))
    return (grad, *zeros, None)


_ll_custom.defvjp(_ll_fwd, _ll_bwd)


@jax.tree_util.register_static
@dataclasses.dataclass(frozen=True)
class _StaticHolder:
    st: SolveSpec


def demo_log_likelihood(reward, demos: DemoArrays, dyn: Dynamics, st: SolveSpec) -> jax.Array:
    """``[M]`` per-demonstration log-likelihood ``sum_t log pi(a_t | s_t)`` (§2).

    Differentiable in ``reward``. For the infinite-horizon model the gradient is computed by
    the adjoint of the soft Bellman fixed point, one forward pass per goal:

    .. math::

        \\frac{\\partial \\ell}{\\partial r} = \\sum_t e_{s_t} + \\sum_k (\\gamma P_\\pi^\\top)^k
        \\mu, \\qquad \\mu = \\sum_t (\\gamma T(\\cdot | s_t, a_t) - e_{s_t}),

    which for deterministic undiscounted moves is feature matching, ``counts(xi) - D_{s_1}``
    (§2, (3.8)). The finite-horizon variant is differentiated through its sweeps.
    """
    return demo_log_likelihood_warm(reward, demos, dyn, st, None)[0]


def demo_log_likelihood_warm(reward, demos: DemoArrays, dyn: Dynamics, st: SolveSpec, init):
    """``([M] log-likelihood, [G, H, W] values)``, the solve warm-started from ``init``
    (``[G, H, W]`` values of a nearby reward for the same goals, or ``None``; §11.4).

    The fixed point, hence the log-likelihood and its gradient (as :func:`demo_log_likelihood`),
    do not depend on ``init``; only the number of sweeps does. The returned values are the
    warm start for the next call and are not differentiated.
    """
    res = demo_log_likelihood_result(reward, demos, dyn, st, init)
    return res.log_likelihood, res.values


def demo_log_likelihood_result(
    reward, demos: DemoArrays, dyn: Dynamics, st: SolveSpec, init=None
) -> LikelihoodResult:
    """:class:`LikelihoodResult` whose ``log_likelihood`` ``[M]`` is differentiable in
    ``reward`` (as :func:`demo_log_likelihood`); the solver's diagnostics (convergence, error,
    rounding) come from the same solve and, like the values, are not differentiated. A
    gradient step and the check of its solves are then one program."""
    if st.horizon is not None:
        res = demo_log_likelihood_plain(reward, demos, dyn, st)
        return res._replace(values=jax.lax.stop_gradient(res.values))
    if init is None:
        G = demos.goals.shape[0]
        init = jnp.full((G,) + reward.shape, NEG, reward.dtype)
    # a traced tolerance (tol_argument) is an argument; a number stays in the static spec
    tol = None if isinstance(st.tol, (int, float)) else jax.lax.stop_gradient(st.tol)
    holder = _StaticHolder(st if tol is None else st._replace(tol=0.0))
    res = _ll_custom(reward, jax.lax.stop_gradient(init), tol, demos, dyn, holder)
    return res._replace(values=jax.lax.stop_gradient(res.values))
