"""Risk-aware planning over the posterior: the path of least CVaR (§11.1), by linear programming.

For a path ``xi`` and the support ``w_1 .. w_K`` (probabilities ``p_k``) of a posterior, the
path's cost ``C_k`` under each vector is that of :mod:`rabrl_jax.nav.path_risk`, and the
risk-aware plan minimises

.. math:: \\lambda\\, \\mathbb{E}[C] + (1 - \\lambda)\\, \\mathrm{CVaR}_\\alpha[C],
    \\qquad \\mathrm{CVaR}_\\alpha[C] = \\min_\\sigma\\ \\sigma + \\frac{1}{\\alpha}
    \\sum_k p_k \\max(C_k - \\sigma, 0)

(Rockafellar-Uryasev). With flows ``x_e >= 0`` on the directed moves between passable cells
(one unit out of the start, into the goal) every ``C_k`` is linear in ``x``, so the problem
is one linear program (scipy's HiGHS), solved over sparse matrices. The costs are written
through ``m`` auxiliary sums ``y = B^T x`` of the cost model's cell basis
(:func:`rabrl_jax.nav.path_risk.cost_model`: ``[1, phi(s)]`` when the costmaps are linear in
``w``, else one indicator per distinct feature vector), so the LP has ``E + m + 1 + K``
variables and about ``S + m + K`` rows whatever ``K``.

The LP may split the unit of flow between paths (a lower bound on what any single path
achieves); :func:`cvar_plan` decomposes the flow into paths, returns the one with the best
exact objective and reports it beside the LP bound (``integer=True`` solves the mixed-integer
program instead, which is exact but slower).
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from rabrl_jax.engine.mdp import move_edges
from rabrl_jax.engine.support import DEFAULT_MASS_TOL, as_support
from rabrl_jax.engine.validation import check_cell
from rabrl_jax.nav.path_risk import (
    MOVE_COSTS,
    basis_sum,
    check_alpha,
    check_c_min,
    cost_model,
    cvar,
    move_basis,
    support_reference,
    unknown_cells,
)

__all__ = ["CVaRPlan", "cvar_plan"]


@dataclasses.dataclass(frozen=True, eq=False)
class CVaRPlan:
    """A risk-aware plan (§11.1).

    Attributes:
      path: ``[T, 2]`` int64 cells, start first, goal last.
      expected_cost: ``E[C]`` of the path under the (support of the) posterior.
      cvar: ``CVaR_alpha[C]`` of the path, exact.
      objective: ``lam * E[C] + (1 - lam) * CVaR_alpha[C]`` of the path.
      lp_bound: the LP optimum, a lower bound on ``objective`` over all paths.
      costs: ``[K, 2]``: per support vector, the path's cost under it and its probability.
      weights: ``[K, D]`` the support vectors.
      alpha: the CVaR level.
      lam: the weight of the mean.
      reference: the costmaps' ``R_ref``.
      dropped_mass: posterior mass left out of the support.
      flow_share: the share of the LP's unit flow that follows the returned path (1: the LP
        solution is this path).
      num_paths: paths in the LP flow's decomposition.
      lp_shape: ``(rows, columns, non-zeros)`` of the LP.
      seconds: wall time (build + solve + extraction).
    """

    path: np.ndarray
    expected_cost: float
    cvar: float
    objective: float
    lp_bound: float
    costs: np.ndarray
    weights: np.ndarray
    alpha: float
    lam: float
    reference: float
    dropped_mass: float
    flow_share: float
    num_paths: int
    lp_shape: tuple[int, int, int]
    seconds: float


def _edges(mdp):
    """Directed moves between passable cells: ``tail [E]``, ``head [E]`` (flat cell ids),
    ``length [E]``."""
    tail, head, move = move_edges(mdp.passable_np, mdp.offsets)
    lengths = np.array([math.hypot(dr, dc) for dr, dc in mdp.offsets])
    return tail, head, lengths[move]


def _decompose(flow, tail, head, start: int, goal: int, max_paths: int = 64, tol: float = 1e-7):
    """Split a unit start-goal flow into paths: ``[(cell ids, share)]``, widest first.

    Walks from the start along the out-move of largest remaining flow; a cycle met on the way
    (numerical noise) is cancelled; at the goal the path's bottleneck is subtracted.
    """
    x = np.where(flow > tol, flow, 0.0).astype(np.float64)
    order = np.argsort(tail, kind="stable")
    t_sorted = tail[order]
    out = []
    for _ in range(max_paths):
        lo, hi = np.searchsorted(t_sorted, [start, start + 1])
        if lo == hi or x[order[lo:hi]].max() <= tol:
            break
        cells, moves = [start], []
        on_walk = {start: 0}
        while cells[-1] != goal:
            v = cells[-1]
            lo, hi = np.searchsorted(t_sorted, [v, v + 1])
            cand = order[lo:hi]
            if cand.size == 0 or x[cand].max() <= tol:
                break  # flow leaks (numerical): give up on this walk
            e = int(cand[np.argmax(x[cand])])
            u = int(head[e])
            if u in on_walk:  # a cycle: cancel it and continue from u
                j = on_walk[u]
                cyc = moves[j:] + [e]
                x[cyc] -= x[cyc].min()
                for c in cells[j + 1 :]:
                    on_walk.pop(c, None)
                cells, moves = cells[: j + 1], moves[:j]
                continue
            on_walk[u] = len(cells)
            cells.append(u)
            moves.append(e)
        if cells[-1] != goal:
            break
        share = float(x[moves].min())
        x[moves] -= share
        out.append((np.array(cells), share))
    return out


def _column_generation(
    model, tail, head, length, move_cost, p, alpha, lam, sid, gid, n_cells, time_limit,
    max_iters: int = 500, rtol: float = 1e-9,
):  # fmt: skip
    """The flow LP by column generation over paths (Dantzig-Wolfe on the path polytope).

    Master: ``min_{lam in simplex} lam_obj E_p[C] + (1 - lam_obj) CVaR_alpha[C]`` with
    ``C = sum_j lam_j C(P_j)`` over the generated paths (the Rockafellar-Uryasev LP, ``K``
    rows). Pricing: with the master's duals ``mu_k`` on the CVaR rows and ``pi`` on the
    convexity row, a path ``P`` has reduced cost ``sum_k q_k C_k(P) - pi``,
    ``q = lam_obj p + mu`` (a probability vector), so the best new column is the shortest path
    on the mixture costmap ``sum_k q_k cost_k`` (Dijkstra). ``min_P q . C(P)`` is a lower bound
    on the optimum for every ``q`` of the risk envelope; the loop stops when it meets the
    master's objective.

    Returns:
      ``(paths [(cell ids, lam_j)], lp_bound, (rows, cols, nnz) of the last master)``.
    """
    import scipy.sparse as sp
    from scipy.optimize import linprog
    from scipy.sparse.csgraph import dijkstra

    A = model.coef
    K = A.shape[0]
    Pm = move_basis(model, tail, head, length, move_cost).tocsr()  # [E, m]
    order = sp.csr_matrix(
        (np.arange(1, tail.size + 1, dtype=np.float64), (tail, head)), shape=(n_cells, n_cells)
    )
    perm = order.data.astype(np.int64) - 1
    graph = order.copy()
    deadline = None if time_limit is None else time.perf_counter() + float(time_limit)

    def shortest(q):
        graph.data = (Pm @ (q @ A))[perm]
        dist, pred = dijkstra(graph, indices=sid, return_predecessors=True)
        ids = [gid]
        while ids[-1] != sid:
            ids.append(int(pred[ids[-1]]))
        return np.array(ids[::-1]), float(dist[gid])

    def column(ids):
        t, h = ids[:-1], ids[1:]
        e = np.asarray(order[t, h]).ravel().astype(np.int64) - 1  # the moves' edge ids
        return A @ np.asarray(Pm[e].sum(0)).ravel()

    cols, paths = [], []
    ids, _ = shortest(p)
    best_lb = -np.inf
    lam_w = np.ones(1)
    master_obj = np.inf
    shape = (0, 0, 0)
    for _ in range(max_iters):
        key = ids.tobytes()
        if any(key == q.tobytes() for q in paths):
            break
        paths.append(ids)
        cols.append(column(ids))
        C = np.stack(cols, axis=1)  # [K, n]
        n = C.shape[1]
        if lam >= 1.0:
            master_obj = float(np.min(p @ C))
            lam_w = np.zeros(n)
            lam_w[int(np.argmin(p @ C))] = 1.0
            q = p
        else:
            # variables: lam [n], sigma, z [K]
            c = np.concatenate([lam * (p @ C), [1.0 - lam], (1.0 - lam) * p / alpha])
            A_ub = sp.hstack([sp.csr_matrix(C), -np.ones((K, 1)), -sp.identity(K)], format="csr")
            A_eq = np.concatenate([np.ones(n), [0.0], np.zeros(K)])[None]
            bounds = [(0.0, None)] * n + [(None, None)] + [(0.0, None)] * K
            res = linprog(
                c, A_ub=A_ub, b_ub=np.zeros(K), A_eq=A_eq, b_eq=[1.0], bounds=bounds,
                method="highs-ds",
            )  # fmt: skip
            if res.status != 0:
                raise ValueError(f"the CVaR master program failed: {res.message}")
            master_obj = float(res.fun)
            lam_w = np.clip(res.x[:n], 0.0, None)
            mu = np.clip(-res.ineqlin.marginals, 0.0, None)
            q = lam * p + mu
            q = q / q.sum()
            shape = (K + 1, n + 1 + K, A_ub.nnz + n)
        ids, value = shortest(q)
        best_lb = max(best_lb, value)
        if value >= master_obj - rtol * max(1.0, abs(master_obj)):
            break
        if deadline is not None and time.perf_counter() > deadline:
            break
    share = lam_w / max(lam_w.sum(), 1e-300)
    out = [(pth, float(sh)) for pth, sh in zip(paths, share, strict=False)]
    out.sort(key=lambda t: -t[1])
    return out, min(best_lb, master_obj) if np.isfinite(best_lb) else master_obj, shape


def cvar_plan(
    mdp,
    posterior,
    start,
    goal,
    *,
    alpha: float = 0.1,
    lam: float = 0.0,
    c_min: float = 1.0,
    reference: float | None = None,
    mass_tol: float = DEFAULT_MASS_TOL,
    move_cost: str = "entered",
    method: str = "columns",
    integer: bool = False,
    time_limit: float | None = None,
    unknown=None,
    unknown_reward: float | None = None,
) -> CVaRPlan:
    """The path minimising ``lam E[C] + (1 - lam) CVaR_alpha[C]`` over the posterior
    (§11.1).

    One linear program over move flows (scipy ``linprog(method="highs")``), with variables
    ``x [E] >= 0`` (directed moves between passable cells), ``y [m]`` (the path's basis
    sums, ``y = B^T x``), ``sigma`` (free) and ``z [K] >= 0``:

    .. math:: \\min\\ \\lambda \\sum_k p_k C_k + (1-\\lambda) (\\sigma + \\tfrac{1}{\\alpha}
        \\textstyle\\sum_k p_k z_k) \\quad \\text{s.t.}\\ N x = e_s - e_g,\\ z_k \\ge C_k -
        \\sigma,\\ C_k = a_k \\cdot y.

    Args:
      mdp: the grid (:class:`rabrl_jax.GridMDP`): features, passable, connectivity.
      posterior: a :class:`rabrl_jax.Posterior` (one beta), an MCMC result (samples as equally
        weighted support), a :class:`rabrl_jax.Support` or a ``(weights [K, D], prob [K])``
        pair (:func:`rabrl_jax.engine.support.as_support`).
      start: ``(row, col)``.
      goal: ``(row, col)``.
      alpha: CVaR level in ``(0, 1]``: ``1`` is the posterior mean cost, smaller is more
        risk-averse.
      lam: weight of the mean in ``[0, 1]``.
      c_min: the costmap's ``c_min`` (§7).
      reference: the costmaps' common ``R_ref``; ``None`` is :func:`support_reference`, the
        largest reward any support vector gives a passable cell (``max(W)`` for one-hot
        features), so that every costmap is linear in ``w``.
      mass_tol: posterior mass that may be left out of the support (reported).
      move_cost: one of :data:`rabrl_jax.nav.path_risk.MOVE_COSTS` (``"entered"``, §11.1, by
        default).
      method: ``"columns"`` (default) solves the LP by column generation over paths: a small
        master LP over a convex combination of paths (HiGHS) and, for pricing, one Dijkstra
        on the mixture costmap ``sum_k q_k cost_k`` of the master's duals ``q``, until no path
        has a negative reduced cost; ``"flows"`` solves the full flow LP at once (HiGHS
        interior point). Both give the same LP optimum.
      integer: solve the mixed-integer flow program (flows in ``{0, 1}``): the exact best
        path, slower. The ``lp_bound`` is still the relaxation's.
      time_limit: optional HiGHS time limit in seconds.
      unknown: optional ``[H, W]`` bool mask of cells perception never observed (e.g.
        :func:`rabrl_jax.unobserved`): their reward is ``unknown_reward`` (default ``min(w_k)``
        for each support vector, as :func:`rabrl_jax.costmap`), not their features' (§7).
      unknown_reward: see ``unknown``.

    Returns:
      :class:`CVaRPlan`.

    Raises:
      ValueError: on bad parameters, a start or goal off the map or on an obstacle, or a goal
        that cannot be reached from the start.
    """
    t0 = time.perf_counter()
    a, lam, cm, sup, s, g, unk, ref = _check_plan_inputs(
        mdp, posterior, start, goal, alpha, lam, c_min, reference, mass_tol, move_cost, method,
        unknown,
    )  # fmt: skip
    W = mdp.shape[1]
    if s == g:
        path = np.array([s], np.int64)
        zeros = np.zeros(sup.prob.size)
        return CVaRPlan(
            path=path,
            expected_cost=0.0,
            cvar=0.0,
            objective=0.0,
            lp_bound=0.0,
            costs=np.stack([zeros, sup.prob], 1),
            weights=sup.weights,
            alpha=a,
            lam=lam,
            reference=ref,
            dropped_mass=sup.dropped_mass,
            flow_share=1.0,
            num_paths=1,
            lp_shape=(0, 0, 0),
            seconds=time.perf_counter() - t0,
        )
    tail, head, length = _edges(mdp)
    sid, gid = _check_reachable(mdp, s, g, tail, head)
    model = cost_model(
        mdp, sup.weights, c_min=cm, reference=ref, unknown=unk, unknown_reward=unknown_reward
    )
    p = sup.prob
    if method == "columns" and not integer:
        paths, lp_bound, shape = _column_generation(
            model, tail, head, length, move_cost, p, a, lam, sid, gid, mdp.shape[0] * W,
            time_limit,
        )  # fmt: skip
    else:
        paths, lp_bound, shape = _flow_program(
            mdp, model, tail, head, length, move_cost, p, a, lam, sid, gid, integer, time_limit
        )
    if not paths:
        raise ValueError("could not extract a path from the LP flow (numerical failure)")
    ids, share, Ck, mean, cv, obj = _best_path(paths, model, move_cost, p, a, lam, W)
    r, c = np.divmod(ids, W)
    path = np.stack([r, c], axis=1).astype(np.int64)
    return CVaRPlan(
        path=path,
        expected_cost=mean,
        cvar=cv,
        objective=obj,
        lp_bound=lp_bound,
        costs=np.stack([Ck, p], axis=1),
        weights=sup.weights,
        alpha=a,
        lam=lam,
        reference=ref,
        dropped_mass=sup.dropped_mass,
        flow_share=share,
        num_paths=len(paths),
        lp_shape=shape,
        seconds=time.perf_counter() - t0,
    )


def _check_plan_inputs(
    mdp, posterior, start, goal, alpha, lam, c_min, reference, mass_tol, move_cost, method,
    unknown,
):  # fmt: skip
    """Checks :func:`cvar_plan`'s arguments and builds the posterior support.

    Returns:
      ``(alpha, lam, c_min, support, start, goal, unknown [H, W] or None, reference)``.
    """
    if method not in ("columns", "flows"):
        raise ValueError(f"method must be 'columns' or 'flows', got {method!r}")
    a = check_alpha(alpha)
    lam = float(lam)
    if not (0.0 <= lam <= 1.0):
        raise ValueError(f"lam must be in [0, 1], got {lam!r}")
    cm = check_c_min(c_min)
    if move_cost not in MOVE_COSTS:
        raise ValueError(f"move_cost must be one of {MOVE_COSTS}, got {move_cost!r}")
    sup = as_support(posterior, mass_tol=mass_tol)
    if sup.weights.shape[1] != mdp.num_features:
        raise ValueError(
            f"the posterior has {sup.weights.shape[1]} features but the map has {mdp.num_features}"
        )
    pas = mdp.passable_np
    s = check_cell(pas, start, "start")
    g = check_cell(pas, goal, "goal")
    unk = unknown_cells(mdp, unknown)
    ref = support_reference(mdp, sup.weights, unk) if reference is None else float(reference)
    if not math.isfinite(ref):
        raise ValueError(f"reference must be finite, got {reference!r}")
    return a, lam, cm, sup, s, g, unk, ref


def _check_reachable(mdp, s, g, tail, head):
    """The flat ids ``(start, goal)`` of two cells, after checking the goal can be reached.

    Raises:
      ValueError: if ``g`` is not in the strongly connected component of ``s``.
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    H, W = mdp.shape
    n_cells = H * W
    graph = sp.csr_matrix((np.ones(tail.size), (tail, head)), shape=(n_cells, n_cells))
    _, comp = connected_components(graph, directed=True, connection="strong")
    sid, gid = s[0] * W + s[1], g[0] * W + g[1]
    if comp[sid] != comp[gid]:
        raise ValueError(f"the goal {g} cannot be reached from the start {s}")
    return sid, gid


def _flow_program(
    mdp, model, tail, head, length, move_cost, p, alpha, lam, sid, gid, integer, time_limit
):
    """The full flow LP (HiGHS interior point), or the mixed-integer program if ``integer``.

    Variables ``x [E]`` (flows), ``y [m]`` (basis sums ``y = B^T x``), ``sigma`` and
    ``z [K]`` (§11.1).

    Returns:
      ``(paths [(cell ids, share)], lp_bound, (rows, cols, nnz))``.
    """
    import scipy.sparse as sp
    from scipy.optimize import linprog

    A = model.coef  # [K, m]
    K, m = A.shape
    E = tail.size
    n_cells = mdp.shape[0] * mdp.shape[1]
    a = alpha
    # variables: x [E], y [m], sigma, z [K]
    P = move_basis(model, tail, head, length, move_cost)  # [E, m]
    nx, ny = E, m
    i_sigma = nx + ny
    nvar = nx + ny + 1 + K
    cost = np.zeros(nvar)
    cost[nx : nx + ny] = lam * (p @ A)
    use_cvar = lam < 1.0
    if use_cvar:
        cost[i_sigma] = 1.0 - lam
        cost[i_sigma + 1 :] = (1.0 - lam) * p / a

    # conservation on passable cells: out - in = e_s - e_g
    cell_ids = np.nonzero(mdp.passable_np.ravel())[0]
    row_of = np.full(n_cells, -1)
    row_of[cell_ids] = np.arange(cell_ids.size)
    S = cell_ids.size
    eidx = np.arange(E)
    N = sp.csr_matrix(
        (
            np.concatenate([np.ones(E), -np.ones(E)]),
            (np.concatenate([row_of[tail], row_of[head]]), np.concatenate([eidx, eidx])),
        ),
        shape=(S, nvar),
    )
    b_flow = np.zeros(S)
    b_flow[row_of[sid]] += 1.0
    b_flow[row_of[gid]] -= 1.0
    # y - P^T x = 0
    Y = sp.hstack([-P.T, sp.identity(m), sp.csr_matrix((m, 1 + K))], format="csr")
    A_eq = sp.vstack([N, Y], format="csr")
    b_eq = np.concatenate([b_flow, np.zeros(m)])
    A_ub = b_ub = None
    if use_cvar:  # a_k . y - sigma - z_k <= 0
        A_ub = sp.hstack(
            [sp.csr_matrix((K, nx)), sp.csr_matrix(A), -np.ones((K, 1)), -sp.identity(K)],
            format="csr",
        )
        b_ub = np.zeros(K)
    x_hi = 1.0 if integer else None
    bounds = [(0.0, x_hi)] * nx + [(None, None)] * (ny + 1) + [(0.0, None)] * K
    options = {} if time_limit is None else {"time_limit": float(time_limit)}
    res = linprog(
        cost, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=bounds, method="highs-ipm",
        options=options,
    )  # fmt: skip
    if res.status != 0:
        raise ValueError(f"the CVaR linear program failed: {res.message}")
    lp_bound = float(res.fun)
    flow = res.x[:nx]
    if integer:
        flow = _integer_flow(cost, A_eq, b_eq, A_ub, b_ub, nx, ny, K, options)
    paths = _decompose(flow, tail, head, sid, gid)
    shape = (
        A_eq.shape[0] + (0 if A_ub is None else A_ub.shape[0]),
        nvar,
        A_eq.nnz + (0 if A_ub is None else A_ub.nnz),
    )
    return paths, lp_bound, shape


def _integer_flow(cost, A_eq, b_eq, A_ub, b_ub, nx, ny, K, options):
    """The flows ``[nx]`` of the mixed-integer program (flows in ``{0, 1}``, scipy ``milp``)."""
    from scipy.optimize import Bounds, LinearConstraint, milp

    nvar = cost.size
    cons = [LinearConstraint(A_eq, b_eq, b_eq)]
    if A_ub is not None:
        cons.append(LinearConstraint(A_ub, -np.inf, b_ub))
    lo = np.array([0.0] * nx + [-np.inf] * (ny + 1) + [0.0] * K)
    hi = np.array([1.0] * nx + [np.inf] * (ny + 1 + K))
    integrality = np.zeros(nvar)
    integrality[:nx] = 1
    mres = milp(
        cost, constraints=cons, integrality=integrality, bounds=Bounds(lo, hi),
        options=options,
    )  # fmt: skip
    if mres.x is None:
        raise ValueError(f"the CVaR mixed-integer program failed: {mres.message}")
    return np.round(mres.x[:nx])


def _best_path(paths, model, move_cost, p, alpha, lam, W):
    """The path with the best exact objective among ``paths`` (ties: the larger share).

    Returns:
      ``(cell ids, share, C [K], E[C], CVaR, objective)``.
    """
    A = model.coef
    best = None
    for ids, share in paths:
        steps = np.column_stack([ids[:-1], ids[1:]])
        r0, c0 = np.divmod(steps[:, 0], W)
        r1, c1 = np.divmod(steps[:, 1], W)
        ln = np.hypot(r1 - r0, c1 - c0)
        Ck = A @ basis_sum(model, steps[:, 0], steps[:, 1], ln, move_cost)
        mean = float(p @ Ck)
        cv = cvar(Ck, p, alpha)
        obj = lam * mean + (1.0 - lam) * cv
        key = (round(obj, 9), -share)
        if best is None or key < best[0]:
            best = (key, ids, share, Ck, mean, cv, obj)
    return best[1:]
