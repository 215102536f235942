"""Ranking candidate demonstration queries by expected information gain (§11.2).

Where should the next demonstration be? For a candidate query ``q = (start, goal)`` the
expected information gain about feature ``i`` is

.. math:: G_i(q) = H(w_i) - \\mathbb{E}_{\\xi \\sim p(\\xi | q)} H(w_i | \\xi), \\qquad
    p(\\xi | q) = \\sum_w p(w)\\, \\pi_w(\\xi | q),

with ``H`` the normalised marginal entropy (3.14) and ``pi_w`` the Boltzmann demonstrator of
§2 for that goal. :func:`suggest_demonstrations` estimates it by Monte Carlo: draw weight
vectors from the posterior, for each a trajectory from its policy from ``start`` towards
``goal``, and update the exact posterior with that trajectory's likelihood under every weight
vector of the posterior's support (:meth:`rabrl_jax.Posterior.support`). One batched solve
(every support vector, ``vmap``) per distinct candidate goal serves all candidates with that
goal and all their draws.
"""

from __future__ import annotations

import math
import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from rabrl_jax.engine.logsum import logsumexp
from rabrl_jax.engine.mdp import GridMDP
from rabrl_jax.engine.mdp.grid import device_array
from rabrl_jax.engine.mdp.simulate import (
    UNREACHABLE,
    bucketed_draw,
    goal_policies_on_buckets,
    path_log_likelihoods,
    sample_paths,
)
from rabrl_jax.engine.posterior import Posterior
from rabrl_jax.engine.selection import DEFAULT_EPSILON, normalized_entropy
from rabrl_jax.engine.support import DEFAULT_MASS_TOL
from rabrl_jax.engine.validation import check_beta, check_cell, check_epsilon

__all__ = [
    "Query",
    "candidate_grid",
    "suggest_demonstrations",
]


class Query(NamedTuple):
    """One candidate demonstration query, with its expected information gain.

    Attributes:
      start: ``(row, col)``.
      goal: ``(row, col)``.
      gain: ``[D]`` expected drop in normalised marginal entropy (3.14) per feature.
      score: ``gain`` summed over the features of interest.
      entropy_after: ``[D]`` the Monte Carlo mean of the entropies after the demonstration.
      gain_se: ``[D]`` Monte Carlo standard error of ``gain``.
      mean_length: mean number of moves of the simulated demonstrations.
      truncated: fraction of simulated demonstrations that did not reach the goal within the
        step bound (their prefix is used as the observation).
      paths: a few simulated demonstrations, ``[T, 2]`` cells each (for drawing).
    """

    start: tuple[int, int]
    goal: tuple[int, int]
    gain: np.ndarray
    score: float
    entropy_after: np.ndarray
    gain_se: np.ndarray
    mean_length: float
    truncated: float
    paths: tuple[np.ndarray, ...]


def _components(mdp: GridMDP) -> np.ndarray:
    """``[H, W]`` connected-component labels of the passable cells under the grid's moves."""
    from scipy import ndimage

    structure = np.ones((3, 3)) if mdp.connectivity == 8 else None
    return ndimage.label(mdp.passable_np, structure=structure)[0]


def candidate_grid(mdp: GridMDP, *, points: int = 3, min_distance: float | None = None):
    """A grid of ``(start, goal)`` candidate pairs on passable cells.

    ``points x points`` evenly spaced cells, each moved to the nearest passable cell (distinct
    cells kept); every unordered pair at least ``min_distance`` cells apart (default a quarter
    of the map's diagonal) whose cells are connected by passable cells becomes a candidate,
    ordered from the cell of lower index.

    Returns:
      A list of ``((r0, c0), (r1, c1))`` pairs.
    """
    if int(points) < 2:
        raise ValueError(f"points must be >= 2, got {points!r}")
    H, W = mdp.shape
    pas = mdp.passable_np
    rr, cc = np.nonzero(pas)
    cells = []
    for r in np.linspace(0, H - 1, int(points)):
        for c in np.linspace(0, W - 1, int(points)):
            j = int(np.argmin((rr - r) ** 2 + (cc - c) ** 2))
            cell = (int(rr[j]), int(cc[j]))
            if cell not in cells:
                cells.append(cell)
    comp = _components(mdp)
    dmin = 0.25 * math.hypot(H, W) if min_distance is None else float(min_distance)
    out = []
    for i, a in enumerate(cells):
        for b in cells[i + 1 :]:
            if comp[a] == comp[b] and math.hypot(a[0] - b[0], a[1] - b[1]) >= dmin:
                out.append((a, b))
    return out


SUPPORT_FLOOR = 32
"""Support vectors per slice of the query's draws and path likelihoods (:func:`support_count`),
and the policy slice on maps up to 32x32 (:func:`policy_slice`)."""


def support_count(K: int) -> int:
    """The padded number of support vectors the query's draws and likelihoods run on: a
    multiple of :data:`SUPPORT_FLOOR`, in slices of that many vectors (copies of ``-inf``
    fill the last slice: no draw and no path uses them). Every program of the query runs on
    one slice (the paths drawn from it, the likelihoods under it), so that every support size
    of an active-learning loop (every demonstration changes the support) shares them; a
    support of several slices costs one call per slice. The policies are solved in slices of
    :func:`policy_slice` vectors."""
    return -(-max(int(K), 1) // SUPPORT_FLOOR) * SUPPORT_FLOOR


def policy_slice(mdp: GridMDP) -> int:
    """Support vectors per policy solve: :data:`SUPPORT_FLOOR` on maps up to 32x32 (their
    bucket), fewer on larger maps (a power of two, at least 4) so that a slice's work stays
    about that of 32 vectors on 32x32 (a small support on a large map then solves few padding
    copies), the same for every support size on a map's bucket."""
    Hb, Wb = mdp.bucket_shape
    fits = SUPPORT_FLOOR * 32 * 32 // (Hb * Wb)
    return max(4, min(SUPPORT_FLOOR, 1 << max(fits, 1).bit_length() - 1))


def _support_draw(key, log_p: np.ndarray, S: int) -> np.ndarray:
    """``[S]`` support indices drawn from ``log_p [K]`` by the inverse of its cumulative sum (on
    the host, float64) at ``S`` uniform variates of ``key``: one program for every ``K``."""
    u = np.asarray(jax.random.uniform(key, (S,)), np.float64)
    p = np.exp(log_p - np.max(log_p))
    cdf = np.cumsum(p) / np.sum(p)
    return np.minimum(np.searchsorted(cdf, u, side="right"), log_p.size - 1)


def _marginal_entropy(log_prob, digits, K: int):
    """``[..., D]`` normalised marginal entropies from ``log_prob [..., N]`` on the support."""
    p = np.exp(log_prob - logsumexp(log_prob, axis=-1, keepdims=True))
    D = digits.shape[1]
    marg = np.zeros(p.shape[:-1] + (D, K))
    for d in range(D):
        for k in range(K):
            marg[..., d, k] = p[..., digits[:, d] == k].sum(-1)
    marg = marg / marg.sum(-1, keepdims=True)
    return normalized_entropy(marg)


def suggest_demonstrations(
    mdp: GridMDP,
    posterior: Posterior,
    candidates=None,
    *,
    key,
    num_samples: int = 64,
    features=None,
    epsilon: float = DEFAULT_EPSILON,
    max_steps: int | None = None,
    mass_tol: float = DEFAULT_MASS_TOL,
    keep_paths: int = 8,
) -> list[Query]:
    """Rank candidate demonstration queries by expected information gain (§11.2).

    For each candidate ``q = (start, goal)`` and each of ``num_samples`` draws ``j``: a weight
    vector ``w_j ~ p(w | D)``, a trajectory ``xi_j ~ pi_{w_j}(. | q)`` (§2, at most
    ``max_steps`` moves) and the updated posterior ``p(w | D, xi_j) ∝ p(w | D) pi_w(xi_j)``
    on the posterior's support. Then

    .. math:: G_i(q) \\approx H(w_i | D) - \\frac{1}{S} \\sum_j H(w_i | D, \\xi_j).

    The ``score`` is ``sum_{i in features} G_i``. Everything is seeded by ``key``: the same key
    gives the same draws and the same ranking (candidate ``c`` uses ``fold_in(key, c)``).

    Args:
      mdp: the grid.
      posterior: the fitted :class:`rabrl_jax.Posterior` (one beta) the queries are ranked
        for; its beta and step cost are the simulated demonstrator's. Before any
        demonstration: :meth:`rabrl_jax.Posterior.from_prior`.
      candidates: a sequence of ``(start, goal)`` cell pairs, or ``None`` for
        :func:`candidate_grid`.
      key: a ``jax.random`` key.
      num_samples: Monte Carlo draws per candidate.
      features: feature indices to score; ``None``: those the entropy rule flags at
        ``epsilon`` (``H >= 1 - epsilon``), or all features if none is flagged.
      epsilon: acceptable risk of the entropy rule (§5), used when ``features`` is None
        (default :data:`rabrl_jax.engine.selection.DEFAULT_EPSILON`, 0.01).
      max_steps: bound on a simulated demonstration's moves; ``None`` is
        ``4 * (H + W)``.
      mass_tol: posterior mass that may be left out of the support
        (:meth:`rabrl_jax.Posterior.support`).
      keep_paths: simulated demonstrations kept per candidate for drawing.

    Returns:
      The candidates as :class:`Query` objects, highest ``score`` first (ties: input order).

    Raises:
      ValueError: on bad parameters, a posterior with several betas, a candidate cell off the
        map or on an obstacle, or a goal that cannot be reached from its start.
      TypeError: on a posterior that is not a :class:`rabrl_jax.Posterior`.
    """
    b, S, T, key = _check_query_args(mdp, posterior, num_samples, max_steps, key, epsilon)
    cand = _check_candidates(mdp, candidates)
    space, c = posterior.space, float(posterior.step_cost)
    sup = posterior.support(mass_tol=mass_tol)
    log_p = np.log(sup.prob)
    digits = space.digits(sup.index)  # [K, D] value index per feature
    h_now = _marginal_entropy(log_p, digits, space.num_values)
    feats = _scored_features(features, epsilon, h_now, mdp.num_features)

    st = mdp.static()
    thetas = b * sup.weights
    results: list[Query | None] = [None] * len(cand)
    goals = []
    for _, g in cand:
        if g not in goals:
            goals.append(g)
    count = support_count(thetas.shape[0])
    for g in goals:
        logpi, conv, values = goal_policies_on_buckets(mdp, thetas, c, g, st, policy_slice(mdp))
        padded, steps = bucketed_draw(logpi, T, count)  # one sample_paths program per bucket
        slices = [
            jax.device_put(padded[i : i + SUPPORT_FLOOR]) for i in range(0, count, SUPPORT_FLOOR)
        ]
        if not bool(np.all(np.asarray(conv))):
            warnings.warn(
                f"soft value iteration did not converge for some weight vectors (goal {g})",
                RuntimeWarning,
                stacklevel=2,
            )
        for ci, (s, gg) in enumerate(cand):
            if gg != g:
                continue
            if values[0, s[0], s[1]] <= UNREACHABLE:
                raise ValueError(f"candidate {ci}: the goal {g} cannot be reached from {s}")
            results[ci] = _candidate_query(
                mdp, slices, s, g, jax.random.fold_in(key, ci), log_p, digits,
                space.num_values, h_now, feats, S, T, steps, keep_paths,
            )  # fmt: skip
    order = sorted(range(len(cand)), key=lambda i: -results[i].score)
    return [results[i] for i in order]


def _check_query_args(mdp, posterior, num_samples, max_steps, key, epsilon):
    """Checks :func:`suggest_demonstrations`' posterior and scalar arguments.

    Returns:
      ``(beta, num_samples, max_steps, key)``.
    """
    if not isinstance(posterior, Posterior):
        raise TypeError(
            "posterior must be a rabrl_jax.Posterior (an exact posterior: the query gains "
            f"update it exactly), got {type(posterior).__name__}"
        )
    space = posterior.space
    if space.num_features != mdp.num_features:
        raise ValueError(
            f"the posterior has {space.num_features} features but the map has {mdp.num_features}"
        )
    if np.ndim(posterior.beta) != 0:
        raise ValueError(
            f"the posterior has several betas ({np.size(posterior.beta)}): fit it with one beta"
        )
    b = check_beta(posterior.beta)
    S = int(num_samples)
    if S != num_samples or S < 1:
        raise ValueError(f"num_samples must be a positive integer, got {num_samples!r}")
    H, W = mdp.shape
    T = 4 * (H + W) if max_steps is None else int(max_steps)
    if (max_steps is not None and T != max_steps) or T < 1:
        raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
    try:
        key = jnp.asarray(key)
        jax.random.fold_in(key, 0)
    except (TypeError, ValueError):
        raise ValueError("key must be a jax.random key, e.g. jax.random.key(0)") from None
    check_epsilon(epsilon)
    return b, S, T, key


def _check_candidates(mdp, candidates):
    """The candidates as a list of ``((row, col), (row, col))`` pairs, checked.

    Raises:
      ValueError: on a malformed pair, a cell off the map or on an obstacle, equal start and
        goal, no candidates, or a goal in another connected component than its start.
    """
    if candidates is None:
        candidates = candidate_grid(mdp)
        if not candidates:
            raise ValueError("the map has no pair of connected candidate cells")
    cand = []
    for i, q in enumerate(candidates):
        try:
            s, g = q
        except (TypeError, ValueError):
            raise ValueError(f"candidate {i} must be a (start, goal) pair, got {q!r}") from None
        s = check_cell(mdp, s, f"candidate {i} start")
        g = check_cell(mdp, g, f"candidate {i} goal")
        if s == g:
            raise ValueError(f"candidate {i}: start and goal are the same cell {s}")
        cand.append((s, g))
    if not cand:
        raise ValueError("no candidates given")
    comp = _components(mdp)
    for i, (s, g) in enumerate(cand):
        if comp[s] != comp[g]:
            raise ValueError(f"candidate {i}: the goal {g} cannot be reached from {s}")
    return cand


def _scored_features(features, epsilon, h_now, D):
    """The feature indices to score: ``features``, else those flagged at ``epsilon``, else all."""
    if features is None:
        flagged = np.nonzero(h_now >= 1.0 - float(epsilon) - 1e-12)[0]
        return flagged if flagged.size else np.arange(D)
    feats = np.atleast_1d(np.asarray(features))
    if (
        feats.size == 0
        or not np.issubdtype(feats.dtype, np.integer)  # 1.7 was truncated, 'mud' int()'s error
        or np.any((feats < 0) | (feats >= D))
    ):
        raise ValueError(f"features must be indices in 0..{D - 1}, got {features!r}")
    return feats.astype(np.int64)


def _candidate_query(
    mdp, slices, s, g, kq, log_p, digits, num_values, h_now, feats, S, T, steps, keep_paths,
):  # fmt: skip
    """One candidate's Monte Carlo expected information gain (§11.2).

    Draws ``S`` support indices from ``log_p [K]``, one simulated demonstration from ``s`` to
    ``g`` under each (``slices``: the policies on the bucketed map, :data:`SUPPORT_FLOOR`
    vectors each, padded with ``-inf``) of at most ``T`` moves: drawn over ``steps >= T``
    (:func:`bucketed_draw`) and cut to ``T`` (on the host, and by the mask of the
    likelihoods), which is the draw over ``T`` steps; and scores the mean entropy drop of the
    updated marginals. Every program here has the shapes of the buckets and of one slice
    only: the paths are drawn under each slice (the draws that fall in it kept; a draw's path
    depends on its own policy and key only) and their likelihoods taken under each slice.

    Returns:
      :class:`Query`.
    """
    k_draw, k_path = jax.random.split(kq)
    draw = _support_draw(k_draw, log_p, S)
    keys = jax.random.split(k_path, S)
    start, goal = jnp.asarray(s, jnp.int32), jnp.asarray(g, jnp.int32)
    offsets = jnp.asarray(np.array(mdp.offsets, np.int32))
    paths = None
    for j, logpi in enumerate(slices):
        mine = draw // SUPPORT_FLOOR == j
        if not mine.any():
            continue
        local = device_array(np.where(mine, draw % SUPPORT_FLOOR, 0).astype(np.int32))
        got = jax.device_get(
            sample_paths(logpi, local, start, goal, keys, offsets, steps, float(mdp.slip))
        )
        paths = got if paths is None else tuple(
            np.where(mine.reshape((-1,) + (1,) * (b.ndim - 1)), b, a)
            for a, b in zip(paths, got, strict=True)
        )  # fmt: skip
    cells, acts, mask, _ = paths
    # the moves after T are not observed (masked in the program)
    dev = device_array(cells), device_array(acts), device_array(mask), device_array(np.int32(T))
    ll = np.concatenate(
        jax.device_get([path_log_likelihoods(logpi, *dev) for logpi in slices])
    )  # [count, S]
    cells, mask = cells[:, : T + 1], mask[:, :T]
    reached = np.all(cells[:, T] == np.asarray(g), axis=-1)  # the goal absorbs
    ll = np.asarray(ll, np.float64)[: log_p.size]  # [K, S]
    post = log_p[None, :] + ll.T  # [S, K]
    h_after = _marginal_entropy(post, digits, num_values)  # [S, D]
    gain = h_now - h_after.mean(0)
    se = h_after.std(0, ddof=1) / math.sqrt(S) if S > 1 else np.zeros(h_now.shape[0])
    lengths = mask.sum(1)
    paths = tuple(cells[j, : lengths[j] + 1].copy() for j in range(min(keep_paths, S)))
    return Query(
        s,
        g,
        gain,
        float(gain[feats].sum()),
        h_after.mean(0),
        se,
        float(lengths.mean()),
        float(1.0 - np.asarray(reached).mean()),
        paths,
    )
