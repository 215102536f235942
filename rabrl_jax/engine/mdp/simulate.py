"""Demonstrations drawn from the Boltzmann demonstrator of §2, beside the forward pass.

The forward pass (:mod:`rabrl_jax.engine.mdp.forward`) propagates the state visitation of
``pi_w(a | s) = exp(Q(s, a) - V(s))``; here single trajectories are sampled from the same
policy (``lax.scan`` over steps, ``vmap`` over draws), with slip as the grid says.
"""

from __future__ import annotations

import functools
import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from rabrl_jax.engine import programs
from rabrl_jax.engine.demonstrations import Demonstration
from rabrl_jax.engine.mdp.forward import log_policy
from rabrl_jax.engine.mdp.grid import (
    GridMDP,
    bucket,
    device_array,
    device_arrays,
    goal_masks,
    reward_map,
)
from rabrl_jax.engine.mdp.solver import compiler_options, soft_value_iteration
from rabrl_jax.engine.mdp.spec import NEG, Dynamics, SolveSpec, static_spec, tol_argument
from rabrl_jax.engine.validation import check_beta, check_cell, check_step_cost, check_weights

__all__ = [
    "UNREACHABLE",
    "bucketed_draw",
    "goal_log_policies",
    "goal_policies_on_buckets",
    "path_log_likelihoods",
    "sample_paths",
    "simulate_demonstration",
]

UNREACHABLE = NEG / 2
"""Soft values at or below this mark a cell from which the goal cannot be reached."""


@functools.partial(jax.jit, static_argnums=(4,))
def goal_log_policies(thetas, c, goal, dyn: Dynamics, st: SolveSpec):
    """Log policies towards one goal for many scaled weight vectors ``theta = beta w``.

    Args:
      thetas: ``[K, D]``.
      c: the step cost.
      goal: ``[2]`` the goal cell.

    Returns:
      ``(log_pi [K, A, H, W], converged [K], values [K, H, W])``.
    """
    mask = goal_masks(goal[None], dyn.passable.shape)[0]

    def one(theta):
        r = reward_map(dyn.features, theta, c)
        vals = soft_value_iteration(r, mask, dyn, st)
        lp = log_policy(vals.values, r, dyn, st)
        return lp, vals.converged, vals.values

    return jax.vmap(one)(thetas)


@functools.lru_cache(maxsize=16)
def _bucketed_policies(st: SolveSpec, platform: str):
    """:func:`goal_log_policies` for ``st``, jitted with the batched solve's XLA options, its
    tolerances an argument (``tol``, :func:`~rabrl_jax.engine.mdp.spec.tol_argument`; ``st.tol``
    is ignored)."""

    def fn(thetas, c, tol, goal, dyn):
        return goal_log_policies.__wrapped__(thetas, c, goal, dyn, st._replace(tol=tol))

    return jax.jit(fn, compiler_options=dict(compiler_options(platform)) or None)


def goal_policies_on_buckets(mdp: GridMDP, thetas, c, goal, st: SolveSpec, slices=None):
    """:func:`goal_log_policies` as the batched posterior solves: on the bucketed map
    (:attr:`GridMDP.solve_dynamics`, padding cells unreachable, results cropped), the vectors
    padded with copies of the last one to a bucketed count, or solved in slices of ``slices``
    vectors (one program for every count), the batched solve's XLA options, and with the
    compilation cache on its program read from disk (:mod:`rabrl_jax.engine.programs`): a new
    support size (inside a bucket, or any with ``slices``) or map size inside a bucket
    compiles nothing.

    Args:
      thetas: ``[K, D]`` scaled weight vectors ``beta w``.
      c: the step cost.
      goal: ``(row, col)``.
      st: :meth:`GridMDP.static` of the solve.
      slices: vectors per call, or ``None``: one call on ``bucket(K)`` vectors.

    Returns:
      ``(log_pi [K, A, H, W], converged [K], values [K, H, W])`` as host arrays.
    """
    thetas = np.asarray(thetas, mdp.dtype)
    K, (H, W) = thetas.shape[0], mdp.shape
    n = -(-K // slices) * slices if slices else bucket(K)
    padded = thetas[np.minimum(np.arange(n), K - 1)]
    spec, platform = static_spec(mdp.solve_spec(st)), jax.devices()[0].platform
    rest = (np.asarray(c, mdp.dtype), tol_argument(st, mdp.dtype), np.asarray(goal, np.int32))
    name = f"rabrl_jax.engine.mdp.simulate.goal_log_policies({spec!r}, {platform!r})"
    fn, step = _bucketed_policies(spec, platform), slices or n
    outs = [  # dispatched asynchronously, fetched together
        programs.cached_call(fn, name, padded[i : i + step], *rest, mdp.solve_dynamics)
        for i in range(0, n, step)
    ]
    logpi, conv, values = (np.concatenate(x) for x in zip(*jax.device_get(outs), strict=True))
    return logpi[:K, :, :H, :W], conv[:K], values[:K, :H, :W]


def bucketed_draw(logpi: np.ndarray, T: int, count=None) -> tuple[np.ndarray, int]:
    """``logpi [K, A, H, W]`` padded to the bucketed count (or ``count``) and map sides
    (``-inf``: no draw uses a padding vector, no path visits a padding cell) and a step count
    at least ``T`` that is the same across a bucket (that of the default ``T = 4 (H + W)`` on
    the bucket's sides, or the bucket of a larger ``T``), so that :func:`sample_paths`
    compiles once per bucket. Keys split from one key are the same whatever their count
    (``jax_threefry_partitionable``), so a draw over more steps that reaches the goal within
    ``T`` moves is the one over ``T`` steps; without that flag, ``T`` steps as given."""
    K, A, H, W = logpi.shape
    Hb, Wb = bucket(H), bucket(W)
    pad = ((0, max(K, count or bucket(K)) - K), (0, 0), (0, Hb - H), (0, Wb - W))
    padded = np.pad(logpi, pad, constant_values=-np.inf)
    if not jax.config.jax_threefry_partitionable:
        return padded, T
    return padded, bucket(max(T, 4 * (Hb + Wb)))


@functools.partial(jax.jit, static_argnums=(6, 7))
def sample_paths(logpi, draw, start, goal, keys, offsets, max_steps: int, slip: float):
    """Simulated demonstrations from ``pi_{draw[j]}`` (§2), ``lax.scan`` over steps.

    Args:
      logpi: ``[K, A, H, W]``.
      draw: ``[S]`` support index of each draw.
      start, goal: ``[2]``.
      keys: ``[S]`` PRNG keys.
      offsets: ``[A, 2]`` move offsets.

    Returns:
      ``cells [S, T+1, 2]``, ``actions [S, T]`` (the executed move), ``mask [S, T]`` (a real
      step), ``reached [S]``.
    """
    A = logpi.shape[1]

    def one(n, key):
        def step(carry, k):
            cell, done = carry
            logits = logpi[n, :, cell[0], cell[1]]
            k1, k2, k3 = jax.random.split(k, 3)
            a = jax.random.categorical(k1, logits)
            if slip > 0.0:  # the move slips to a uniformly chosen other available move
                avail = logits > UNREACHABLE
                other = jnp.where(avail & (jnp.arange(A) != a), 0.0, -jnp.inf)
                b = jax.random.categorical(k3, other)
                slips = (jax.random.uniform(k2) < slip) & jnp.any(jnp.isfinite(other))
                a = jnp.where(slips, b, a)
            nxt = jnp.where(done, cell, cell + offsets[a])
            real = ~done
            done = done | jnp.all(nxt == goal)
            return (nxt, done), (nxt, a, real)

        ks = jax.random.split(key, max_steps)
        (_, done), (cells, acts, real) = jax.lax.scan(step, (start, jnp.all(start == goal)), ks)
        return jnp.concatenate([start[None], cells]), acts, real, done

    return jax.vmap(one)(draw, keys)


@jax.jit
def path_log_likelihoods(logpi, cells, actions, mask, max_steps):
    """``[K, S]``: ``sum_t log pi_k(a_t | s_t)`` over the first ``max_steps`` moves of every
    simulated path under every vector.

    Args:
      logpi: ``[K, A, H, W]``.
      cells: ``[S, T+1, 2]``, actions ``[S, T]``, mask ``[S, T]`` (of :func:`sample_paths`).
      max_steps: int scalar, the moves observed (an argument: one program for every value).
    """
    rows, cols = cells[:, :-1, 0], cells[:, :-1, 1]  # [S, T]
    terms = logpi[:, actions, rows, cols]  # [K, S, T]
    seen = mask & (jnp.arange(mask.shape[1]) < max_steps)
    return jnp.sum(jnp.where(seen[None], terms, 0.0), axis=-1)


def simulate_demonstration(
    mdp: GridMDP,
    weights,
    start,
    goal,
    *,
    beta: float,
    step_cost: float,
    key,
    max_steps: int | None = None,
    max_tries: int = 16,
) -> Demonstration:
    """A demonstration drawn from the Boltzmann demonstrator of §2 for ``weights``.

    Moves are sampled from ``pi_w(a | s) = exp(Q(s, a) - V(s))`` (with slip as the grid says)
    from ``start`` until ``goal``; a draw that has not reached the goal after ``max_steps``
    moves (default ``4 * (H + W)``) is discarded and redrawn with the next key, up to
    ``max_tries`` times.

    Args:
      mdp: the grid.
      weights: ``[D]`` the demonstrator's weights.
      start, goal: ``(row, col)``.
      beta: the demonstrator's confidence.
      step_cost: ``c``.
      key: a ``jax.random`` key.

    Returns:
      A :class:`rabrl_jax.Demonstration`.

    Raises:
      ValueError: on bad cells, an unreachable goal, or no draw reaching the goal.
    """
    b = check_beta(beta)
    c = check_step_cost(step_cost)
    w = check_weights(mdp, weights)
    if w.ndim != 1:
        raise ValueError(f"weights must have shape [D], got {w.shape}")
    s = check_cell(mdp, start, "start")
    g = check_cell(mdp, goal, "goal")
    if s == g:
        raise ValueError(f"start and goal are the same cell {s}")
    H, W = mdp.shape
    T = 4 * (H + W) if max_steps is None else int(max_steps)
    st = mdp.static()
    logpi, conv, values = goal_policies_on_buckets(mdp, b * w[None], c, g, st)
    if float(values[0, s[0], s[1]]) <= UNREACHABLE:
        raise ValueError(f"the goal {g} cannot be reached from {s}")
    why = "" if bool(conv[0]) else _unconverged_note(mdp, w, b, c)
    logpi, steps = bucketed_draw(logpi, T)
    args = device_arrays(
        logpi, np.zeros(1, np.int32), np.asarray(s, np.int32), np.asarray(g, np.int32)
    )
    offsets = device_array(np.array(mdp.offsets, np.int32))
    for k in jax.random.split(key, int(max_tries)):
        cells, _, mask, reached = jax.device_get(
            sample_paths(*args, k[None], offsets, steps, float(mdp.slip))
        )
        n = int(mask[0].sum())  # the real moves: the goal is reached at the last one
        if bool(reached[0]) and n <= T:
            return Demonstration(cells[0, : n + 1])
    raise ValueError(
        f"no simulated demonstration reached the goal {g} within {T} moves in {max_tries} tries"
        + (f" ({why})" if why else "")
    )


def _unconverged_note(mdp: GridMDP, w: np.ndarray, b: float, c: float) -> str:
    """Warn that the demonstrator's soft values did not converge (its policy, drawn from, is
    not the fixed point's); returns the warning's text. Convergence is guaranteed when
    ``c > beta max_s w . phi(s) + log |A|`` (§2): the bound is given."""
    phi = np.asarray(mdp.features_np, np.float64)[np.asarray(mdp.passable_np, bool)]
    bound = b * float((phi @ np.asarray(w, np.float64)).max()) + math.log(len(mdp.offsets))
    text = (
        f"soft value iteration did not converge for these weights (step_cost {c:g}; it "
        f"converges for any step_cost above beta * max_s w . phi(s) + log |A| = {bound:.3g}): "
        "the draws follow a policy that is not the demonstrator's; raise step_cost, or "
        "SolverOptions.max_iters on a map with very long paths"
    )
    warnings.warn(f"simulate_demonstration: {text}", RuntimeWarning, stacklevel=3)
    return text
