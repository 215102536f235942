"""The discrete reward space and the exact posterior over it (§3-4).

``log P(w | D) = log P(D | w) + log P(w) - log P(D)`` at every one of the ``|W|^D`` weight
vectors (3.3), normalised with ``logsumexp``. Soft value iteration runs batched (``vmap``)
over weight vectors, in chunks sized to a memory budget, with one value iteration per distinct
goal among the demonstrations, and the chunk is split across all devices.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from scipy.special import logsumexp

from rabrl_jax.engine import guards, selection
from rabrl_jax.engine import priors as _priors
from rabrl_jax.engine.devices import batch_map, resolve_devices
from rabrl_jax.engine.mdp import (
    DemoArrays,
    Dynamics,
    GridMDP,
    SolverOptions,
    SolveSpec,
    bucket,
    check_solves,
    demo_arrays,
    demo_log_likelihood_plain,
    device_array,
    pad_demo_arrays,
    reward_map,
    solver_for,
)
from rabrl_jax.engine.support import DEFAULT_MASS_TOL, Support
from rabrl_jax.engine.validation import check_betas

DEFAULT_MEMORY_BUDGET = 1 << 30
"""Default memory budget per device for one chunk of the batched solve (1 GiB)."""

DEFAULT_STEP_COST_MARGIN = 0.5
"""Margin added to the convergence bound of the step cost (§2)."""

_BYTES_PER_CELL_FACTOR = 10  # live [H, W] arrays per (weight vector, goal) during a sweep


class RewardSpace:
    """The discrete reward space ``W^D`` (§3).

    Args:
      values: the value set ``W`` (e.g. ``(-2, -1, 0, 1)``); may be non-uniformly spaced.
        At least 2 distinct finite values.
      num_features: ``D``.

    Attributes:
      values: ``[K]`` float64.
      num_features: ``D``.
      size: ``K ** D``.
      weights: ``[K ** D, D]`` in ``itertools.product(values, repeat=D)`` order (the first
        feature varies slowest).
    """

    def __init__(self, values, num_features: int):
        v = np.asarray(values, dtype=np.float64).ravel()
        if v.size == 0:
            raise ValueError("the value set W is empty")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"the value set W must be finite, got {v.tolist()}")
        if np.unique(v).size != v.size:
            raise ValueError(f"the value set W has repeated values: {v.tolist()}")
        if v.size < 2:
            raise ValueError(f"the value set W needs at least 2 values, got {v.tolist()}")
        if int(num_features) != num_features or num_features < 1:
            raise ValueError(f"num_features must be a positive integer, got {num_features!r}")
        self.values = v
        self.values.setflags(write=False)
        self.num_features = int(num_features)
        self.size = int(v.size) ** self.num_features
        self._weights = None

    @property
    def num_values(self) -> int:
        return int(self.values.size)

    def weights_range(self, start: int, stop: int) -> np.ndarray:
        """Weight vectors ``[stop - start, D]`` with flat indices ``start .. stop - 1``."""
        idx = np.arange(start, stop, dtype=np.int64)
        digits = np.unravel_index(idx, (self.num_values,) * self.num_features)
        return self.values[np.stack(digits, axis=-1)]

    @property
    def weights(self) -> np.ndarray:
        if self._weights is None:
            w = self.weights_range(0, self.size)
            w.setflags(write=False)
            self._weights = w
        return self._weights

    def __repr__(self) -> str:
        return (
            f"RewardSpace(values={self.values.tolist()}, num_features={self.num_features}, "
            f"size={self.size})"
        )


def max_reward(mdp: GridMDP, values) -> float:
    """``max_{w in W^D, s passable} w . phi(s)``: per cell, each feature takes ``max(W)`` where
    ``phi_i >= 0`` and ``min(W)`` where ``phi_i < 0``."""
    v = np.asarray(values, dtype=np.float64)
    phi = mdp.features_np[mdp.passable_np]
    best = np.maximum(phi * v.max(), phi * v.min()).sum(-1)
    return float(best.max())


def default_step_cost(mdp: GridMDP, space, beta, margin: float = DEFAULT_STEP_COST_MARGIN) -> float:
    """The default step cost (§2): the convergence bound plus a margin,

    .. math:: c = \\beta_{max} \\max_{w, s} w \\cdot \\phi(s) + \\log |A| + \\text{margin},

    which for one-hot features is ``beta * max(W) + log(A) + margin``. With several ``beta`` the
    largest is used, so every weight vector and every ``beta`` share one ``c``.
    """
    values = space.values if isinstance(space, RewardSpace) else space
    b = float(np.max(np.asarray(beta, dtype=np.float64)))
    return b * max(max_reward(mdp, values), 0.0) + math.log(mdp.num_actions) + float(margin)


class Diagnostics(NamedTuple):
    """Solver diagnostics of a posterior.

    Attributes:
      goals: ``[G, 2]`` the distinct goals.
      nonconverged: ``[B, G]`` number of weight vectors whose value iteration for that goal did
        not converge (0 everywhere is good).
      max_iters_used: largest number of sweeps any solve took.
      impossible: ``[B, M]`` number of weight vectors under which demonstration ``m`` has
        likelihood 0.
      seconds: wall time of the solve.
    """

    goals: np.ndarray
    nonconverged: np.ndarray
    max_iters_used: int
    impossible: np.ndarray
    seconds: float


@dataclasses.dataclass(frozen=True, eq=False)
class Posterior:
    """The exact posterior over a discrete reward space (§4).

    With a scalar ``beta`` the arrays have no leading axis; with ``B`` betas they have a
    leading ``[B]`` axis.

    Attributes:
      space: the :class:`RewardSpace`.
      beta: scalar, or ``[B]``.
      step_cost: the step cost ``c`` that was used.
      log_prob: ``[N]`` or ``[B, N]`` normalised log posterior.
      log_likelihood: ``[N]`` or ``[B, N]`` log P(demos | w), summed over demonstrations.
      log_prior: ``[N]``.
      demo_log_likelihood: ``[N, M]`` or ``[B, N, M]`` per demonstration.
      diagnostics: :class:`Diagnostics`.
    """

    space: RewardSpace
    beta: float | np.ndarray
    step_cost: float
    log_prob: np.ndarray
    log_likelihood: np.ndarray
    log_prior: np.ndarray
    demo_log_likelihood: np.ndarray
    diagnostics: Diagnostics

    @property
    def weights(self) -> np.ndarray:
        """``[N, D]`` weight vectors."""
        return self.space.weights

    @property
    def values(self) -> np.ndarray:
        """``[K]`` the value set ``W``."""
        return self.space.values

    @property
    def prob(self) -> np.ndarray:
        return np.exp(self.log_prob)

    def marginals(self) -> np.ndarray:
        """``[D, K]`` (or ``[B, D, K]``) marginal of each feature over ``W`` (3.13)."""
        return selection.marginals_from_log_prob(
            self.log_prob, self.space.num_values, self.space.num_features
        )

    def entropy(self) -> np.ndarray:
        """``[D]`` (or ``[B, D]``) normalised marginal entropy (3.14), in ``[0, 1]``."""
        return selection.normalized_entropy(self.marginals())

    def mean(self) -> np.ndarray:
        """``[D]`` (or ``[B, D]``) posterior mean weights."""
        return self.marginals() @ self.space.values

    def map_weights(self) -> np.ndarray:
        """``[D]`` (or ``[B, D]``) maximum a posteriori weight vector."""
        return self.space.weights[np.argmax(self.log_prob, axis=-1)]

    def risk_averse_weights(self, epsilon) -> np.ndarray:
        """See :func:`rabrl_jax.risk_averse_weights`."""
        return selection.risk_averse_weights(self, epsilon)

    def support(self, *, mass_tol: float = DEFAULT_MASS_TOL) -> Support:
        """The weight vectors that carry the posterior's mass (:meth:`Support.from_log_prob`):
        the least probable ones whose total mass is at most ``mass_tol`` are left out.

        Raises:
          ValueError: on a posterior with several betas or a bad ``mass_tol``.
        """
        return Support.from_log_prob(self.log_prob, self.space.weights, mass_tol=mass_tol)


# ----------------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=32)
def _chunk_fn(st: SolveSpec, sub: int):
    """Per-device batched solve: ``thetas [n, D]`` -> (ll [n, M], converged [n, G], iters),
    in sub-batches of ``sub`` vectors (0: one ``vmap`` over all ``n``)."""

    def fn(thetas, c, arrays: DemoArrays, dyn: Dynamics):
        def one(theta):
            res = demo_log_likelihood_plain(reward_map(dyn.features, theta, c), arrays, dyn, st)
            return res.log_likelihood, res.converged, res.num_iters

        if sub and sub < thetas.shape[0]:
            return jax.lax.map(one, thetas, batch_size=sub)
        return jax.vmap(one)(thetas)

    return fn


def sub_batch_for(mdp: GridMDP, num_goals: int, st: SolveSpec) -> int:
    """Weight vectors per sub-batch: the solver's working set
    (:attr:`~rabrl_jax.engine.mdp.Solver.sub_batch_bytes`) over one vector's.

    A chunk's weight vectors are solved ``lax.map``-ed in sub-batches, each with its own
    while-loops: the sweeps then run from cache, and a vector stops when it has converged
    instead of waiting for the slowest of the whole chunk."""
    return max(1, solver_for(st).sub_batch_bytes // bytes_per_vector(mdp, num_goals))


def bytes_per_vector(mdp: GridMDP, num_goals: int) -> int:
    """Estimated working memory of one (weight vector x all goals) solve."""
    H, W = mdp.shape
    return _BYTES_PER_CELL_FACTOR * num_goals * (H + 2) * (W + 2) * mdp.dtype.itemsize


def chunk_size_for(mdp: GridMDP, num_goals: int, memory_budget: int, num_devices: int) -> int:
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


def solve_batch(
    mdp: GridMDP,
    arrays: DemoArrays,
    thetas: np.ndarray,
    step_cost: float,
    st: SolveSpec,
    *,
    chunk: int,
    devices,
    on_chunk=None,
    progress=None,
    sub_batch: int | None = None,
):
    """Per-demonstration log-likelihoods for many scaled weight vectors ``theta = beta w``.

    Args:
      thetas: ``[n, D]``.
      chunk: vectors per chunk (a multiple of ``len(devices)``).
      on_chunk: optional ``callback(index, start, stop)`` after each chunk.
      progress: optional tqdm-like object with ``update(n)``.
      sub_batch: vectors solved together inside a chunk (0: one ``vmap`` over the chunk);
        ``None`` (default): :func:`sub_batch_for`.

    Returns:
      ``(ll [n, M] float64, converged [n, G] bool, iters [n, G] int)``.
    """
    n = thetas.shape[0]
    M = arrays.cells.shape[0]
    G = arrays.goals.shape[0]
    ll = np.empty((n, M), np.float64)
    conv = np.empty((n, G), bool)
    iters = np.empty((n, G), np.int64)
    ndev = len(devices)
    chunk = min(chunk, -(-n // ndev) * ndev)
    if sub_batch is None:
        sub_batch = sub_batch_for(mdp, G, st)
    # every call has one shape: `sub_batch` vectors per device (bucketed maps and demos),
    # whatever the number of vectors beyond it (sub_batch 0: one vmap over each device's chunk)
    per_dev = bucket(-(-n // ndev))  # few vectors: a bucketed sub-batch, not a whole one
    rows = ndev * min(int(sub_batch), chunk // ndev, per_dev) if sub_batch else chunk
    run = batch_map(_chunk_fn(mdp.solve_spec(st), 0), devices)
    padded, dyn = pad_demo_arrays(arrays), mdp.solve_dynamics
    c = jnp.asarray(step_cost, mdp.dtype)
    for k, start in enumerate(range(0, n, chunk)):
        stop = min(start + chunk, n)
        outs = []
        for s0 in range(start, stop, rows):  # dispatched asynchronously, fetched together
            block = np.zeros((rows, thetas.shape[1]), np.float64)
            block[: min(rows, stop - s0)] = thetas[s0 : min(s0 + rows, stop)]
            outs.append(run(device_array(block, mdp.dtype), c, padded, dyn))
        a, b, i = (
            np.concatenate(x)[: stop - start] for x in zip(*jax.device_get(outs), strict=True)
        )
        ll[start:stop] = a[:, :M]
        conv[start:stop] = b[:, :G]
        iters[start:stop] = i[:, :G]
        if on_chunk is not None:
            on_chunk(k, start, stop)
        if progress is not None:
            progress.update(stop - start)
    return ll, conv, iters


def discrete_posterior(
    mdp: GridMDP,
    demos,
    space: RewardSpace,
    *,
    beta,
    prior,
    step_cost: float | None = None,
    options: SolverOptions | None = None,
    memory_budget: int = DEFAULT_MEMORY_BUDGET,
    devices=None,
    progress: bool = False,
    max_seconds: float | None = guards.DEFAULT_MAX_SECONDS,
) -> Posterior:
    """The exact posterior at every weight vector of ``space`` (§4, (3.3)).

    .. math:: \\log P(w | D) = \\sum_i \\log P(\\xi_i | w) + \\log P(w) - \\log P(D)

    Args:
      mdp: the grid.
      demos: a :class:`Demonstration` or a sequence of them.
      space: the :class:`RewardSpace`; its ``num_features`` must equal the map's ``D``.
      beta: demonstrator confidence ``>= 0``, or a 1-D array of them (then every array of the
        result has a leading ``[B]`` axis; all betas run in the same batched pass).
      prior: a prior from :mod:`rabrl_jax.engine.priors`, or a log-prior array ``[|W|^D]``.
      step_cost: ``c``; ``None`` uses :func:`default_step_cost` (recorded on the result).
      options: :class:`SolverOptions`.
      memory_budget: bytes per device for one chunk of the batched solve.
      devices: ``None`` for all local devices, an int for the first ``n``, or a list.
      progress: show a progress bar over weight vectors.
      max_seconds: refuse a space whose estimated solve time (:func:`rabrl_jax.estimate_sweep`)
        is longer (default 1 hour, :data:`rabrl_jax.engine.guards.DEFAULT_MAX_SECONDS`);
        ``None`` for no limit.

    Returns:
      :class:`Posterior`.

    Raises:
      ValueError: on bad input, a space too large for the memory budget or ``max_seconds``, a
        step cost below the convergence bound, rewards too large to resolve, a likelihood that
        cannot be normalised, or a demonstration that is impossible under every weight vector
        (with its index) (:mod:`rabrl_jax.engine.guards`).
    """
    if not isinstance(space, RewardSpace):
        raise TypeError(f"space must be a RewardSpace, got {type(space).__name__}")
    if space.num_features != mdp.num_features:
        raise ValueError(
            f"the reward space has {space.num_features} features but the map has {mdp.num_features}"
        )
    betas, scalar = check_betas(beta)
    prior = _priors.resolve(prior)
    default_c = default_step_cost(mdp, space, betas)
    c = default_c if step_cost is None else float(step_cost)
    if not math.isfinite(c):
        raise ValueError(f"step_cost must be finite, got {step_cost!r}")
    arrays = demo_arrays(mdp, demos)
    st = mdp.static(options)
    guards.check_reward_scale(mdp, space, betas)
    guards.check_step_cost(mdp, space, betas, c, st, default_c)
    devs = resolve_devices(devices)
    G = int(arrays.goals.shape[0])
    M = int(arrays.cells.shape[0])
    chunk = chunk_size_for(mdp, G, memory_budget, len(devs))
    N = space.size
    B = betas.size
    total_bytes = B * N * (M + 2 * G) * 8 + N * space.num_features * 8
    if total_bytes > 8 * int(memory_budget) * len(devs) and total_bytes > 4 << 30:
        raise ValueError(
            f"the reward space has {N} weight vectors x {B} betas: its results alone need "
            f"{total_bytes / 2**30:.1f} GiB of host memory; use fewer values or features, or "
            f"MCMC (rabrl_jax.mcmc_posterior)"
        )
    guards.check_duration(
        mdp,
        demos,
        space,
        betas,
        options=options,
        devices=devs,
        memory_budget=memory_budget,
        max_seconds=max_seconds,
    )
    log_prior = prior.log_prob(space)
    if not np.any(np.isfinite(log_prior)):
        raise ValueError("the prior gives probability 0 to every weight vector")
    thetas = (betas[:, None, None] * space.weights[None]).reshape(B * N, space.num_features)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=B * N, unit="w", desc="posterior")
    t0 = time.perf_counter()
    try:
        ll, conv, iters = solve_batch(
            mdp, arrays, thetas, c, st, chunk=chunk, devices=devs, progress=bar
        )
    finally:
        if bar is not None:
            bar.close()
    seconds = time.perf_counter() - t0
    post = assemble_posterior(space, betas, scalar, c, arrays, ll, conv, iters, log_prior, seconds)
    # float32 precision on long paths (§2): checked at the MAP weights of each beta
    maps = np.reshape(post.map_weights(), (-1, space.num_features))
    for b, w_map in zip(betas, maps, strict=True):
        check_solves(
            mdp,
            demos,
            w_map,
            beta=float(b),
            step_cost=c,
            options=options,
            what="discrete_posterior (at the MAP weights)",
            convergence=False,
        )
    return post


def assemble_posterior(
    space, betas, scalar, c, arrays, ll, conv, iters, log_prior, seconds
) -> Posterior:
    B, N = betas.size, space.size
    M = ll.shape[1]
    demo_ll = ll.reshape(B, N, M)
    impossible = np.sum(demo_ll == -np.inf, axis=1)  # [B, M]
    nonconv = np.sum(~conv.reshape(B, N, -1), axis=1)  # [B, G]
    for m in range(M):
        if np.all(impossible[:, m] == N):
            raise ValueError(
                f"demonstration {m} is impossible under every weight vector (its goal cannot be "
                f"reached from its cells under this model, e.g. a finite horizon shorter than "
                f"the demonstration)"
            )
    if np.any(np.isnan(demo_ll)):
        raise ValueError(
            "the log-likelihood is NaN for some weight vectors: the soft values diverged; "
            "raise step_cost (see rabrl_jax.default_step_cost)"
        )
    goals = np.asarray(arrays.goals)
    if nonconv.any():
        warnings.warn(
            f"soft value iteration did not converge for {int(nonconv.sum())} (weight vector, "
            f"goal) pairs; raise SolverOptions.max_iters or step_cost",
            RuntimeWarning,
            stacklevel=3,
        )
    total = demo_ll.sum(-1)  # [B, N]
    joint = total + log_prior[None]
    z = logsumexp(joint, axis=-1, keepdims=True)
    if not np.all(np.isfinite(z)):
        raise ValueError(
            "every weight vector with non-zero prior has likelihood 0 for these demonstrations"
        )
    log_prob = joint - z
    guards.check_normalised(log_prob, total, betas)
    diag = Diagnostics(goals, nonconv, int(iters.max()), impossible, seconds)
    if scalar:
        return Posterior(
            space, float(betas[0]), c, log_prob[0], total[0], log_prior, demo_ll[0], diag
        )
    return Posterior(space, betas, c, log_prob, total, log_prior, demo_ll, diag)
