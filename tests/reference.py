"""Plain float64 numpy reference of the demonstrator model (§2), written with Python loops
over cells, independent of the engine: value iteration from a finite start, the
log-likelihood of a demonstration, and the expected visitation by a dense linear solve."""

from __future__ import annotations

import numpy as np

# the maze layout is data, not part of the oracle: it comes from the package
from rabrl_jax.scenarios.mazes import serpentine  # noqa: F401

MOVES_8 = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))
MOVES_4 = ((-1, 0), (0, -1), (0, 1), (1, 0))


def offsets(connectivity):
    return MOVES_8 if connectivity == 8 else MOVES_4


def available(pas, i, j, offs):
    """List of (action index, next cell) available from (i, j)."""
    H, W = pas.shape
    out = []
    for a, (dr, dc) in enumerate(offs):
        r, c = i + dr, j + dc
        if 0 <= r < H and 0 <= c < W and pas[r, c]:
            out.append((a, (r, c)))
    return out


def reachable(pas, goal, offs):
    """Cells from which the goal can be reached (breadth-first search on the move graph)."""
    seen = np.zeros(pas.shape, bool)
    seen[goal] = True
    frontier = [goal]
    while frontier:
        nxt = []
        for i, j in frontier:
            for _, (r, c) in available(pas, i, j, offs):
                if not seen[r, c]:
                    seen[r, c] = True
                    nxt.append((r, c))
        frontier = nxt
    return seen & pas


def neighbours(pas, offs):
    """``{(i, j): available(pas, i, j, offs)}`` for every cell (computed once per solve)."""
    H, W = pas.shape
    return {(i, j): available(pas, i, j, offs) for i in range(H) for j in range(W)}


def transition(pas, i, j, a, offs, slip, av=None):
    """{next cell: probability} for intended move ``a`` from (i, j) (§1); ``av``: the moves
    available from (i, j) when already known."""
    av = available(pas, i, j, offs) if av is None else av
    cells = dict(av)
    if slip == 0 or len(av) == 1:
        return {cells[a]: 1.0}
    out = {}
    for b, s in av:
        p = (1 - slip) if b == a else slip / (len(av) - 1)
        out[s] = out.get(s, 0.0) + p
    return out


def q_values(V, r, pas, i, j, offs, slip, gamma, av=None):
    """{action: Q(s, a)} at cell (i, j); ``av`` as in :func:`transition`."""
    av = available(pas, i, j, offs) if av is None else av
    out = {}
    for a, _ in av:
        ev = sum(p * V[s] for s, p in transition(pas, i, j, a, offs, slip, av).items())
        out[a] = r[i, j] + gamma * ev
    return out


def lse(x):
    x = np.asarray(list(x), float)
    m = x.max()
    return m + np.log(np.exp(x - m).sum())


def values(
    phi,
    pas,
    w,
    beta,
    c,
    goal,
    *,
    connectivity=8,
    slip=0.0,
    gamma=1.0,
    horizon=None,
    tol=1e-13,
    max_iters=100000,
):
    """Soft values; ``-inf`` where the goal cannot be reached.

    Infinite horizon: iterate from ``V = 0`` on reachable cells (a finite start, unlike the
    engine's) to ``tol``. Finite horizon: exactly ``horizon`` sweeps from ``-inf``.
    """
    offs = offsets(connectivity)
    H, W, _ = phi.shape
    r = beta * phi @ np.asarray(w, float) - c
    nb = neighbours(pas, offs)
    if horizon is not None:
        V = np.full((H, W), -np.inf)
        V[goal] = 0.0
        for _ in range(horizon):
            new = np.full((H, W), -np.inf)
            for i in range(H):
                for j in range(W):
                    if not pas[i, j]:
                        continue
                    if (i, j) == goal:
                        new[i, j] = 0.0
                        continue
                    qs = [
                        q
                        for q in q_values(V, r, pas, i, j, offs, slip, gamma, nb[i, j]).values()
                        if q > -np.inf
                    ]
                    new[i, j] = lse(qs) if qs else -np.inf
            V = new
        return V
    reach = reachable(pas, goal, offs)
    V = np.where(reach, 0.0, -np.inf)
    for _ in range(max_iters):
        new = V.copy()
        for i in range(H):
            for j in range(W):
                if not reach[i, j] or (i, j) == goal:
                    continue
                new[i, j] = lse(q_values(V, r, pas, i, j, offs, slip, gamma, nb[i, j]).values())
        diff = np.max(np.abs(new[reach] - V[reach]))
        V = new
        if diff < tol:
            break
    return V


def demo_log_likelihood(
    phi, pas, w, beta, c, cells, *, connectivity=8, slip=0.0, gamma=1.0, horizon=None, V=None
):
    """``sum_t log pi(a_t | s_t)`` for one demonstration; ``V``: the :func:`values` of its goal
    under the same arguments when already computed."""
    offs = offsets(connectivity)
    goal = tuple(cells[-1])
    if V is None:
        V = values(
            phi,
            pas,
            w,
            beta,
            c,
            goal,
            connectivity=connectivity,
            slip=slip,
            gamma=gamma,
            horizon=horizon,
        )
    r = beta * phi @ np.asarray(w, float) - c
    total = 0.0
    for s, s1 in zip(cells[:-1], cells[1:]):
        i, j = s
        if V[i, j] == -np.inf:
            return -np.inf
        q = q_values(V, r, pas, i, j, offs, slip, gamma)
        a = offs.index((s1[0] - i, s1[1] - j))
        finite = [v for v in q.values() if v > -np.inf]
        total += q[a] - lse(finite)
    return total


_TABLES: dict = {}


def log_likelihood_table(phi, pas, weights, beta, c, demos, **kw):
    """``[K, M]``: :func:`demo_log_likelihood` of demonstration ``m`` under weight vector ``k``.
    Memoised on the arguments' values, so that tests that check the same problem (each dtype,
    each sub-batch size) run the loops once."""
    weights = np.asarray(weights, float)
    key = (
        np.asarray(phi, float).tobytes(),
        phi.shape,
        np.asarray(pas, bool).tobytes(),
        weights.tobytes(),
        weights.shape,
        float(beta),
        float(c),
        tuple(np.asarray(d).tobytes() for d in demos),
        tuple(sorted(kw.items())),
    )
    if key not in _TABLES:
        _TABLES[key] = np.array(
            [[demo_log_likelihood(phi, pas, w, beta, c, d, **kw) for d in demos] for w in weights]
        )
    return _TABLES[key].copy()


def visitation(phi, pas, w, beta, c, start, goal, *, connectivity=8, slip=0.0, gamma=1.0):
    """Expected state visitation ``D = mu0 (I - gamma P)^{-1}`` over non-goal reachable cells,
    by a dense linear solve (the goal absorbs and is not counted)."""
    offs = offsets(connectivity)
    V = values(phi, pas, w, beta, c, goal, connectivity=connectivity, slip=slip, gamma=gamma)
    r = beta * phi @ np.asarray(w, float) - c
    H, W, _ = phi.shape
    cells = [(i, j) for i in range(H) for j in range(W) if np.isfinite(V[i, j]) and (i, j) != goal]
    index = {s: k for k, s in enumerate(cells)}
    P = np.zeros((len(cells), len(cells)))
    for s in cells:
        q = q_values(V, r, pas, s[0], s[1], offs, slip, gamma)
        z = lse(q.values())
        for a, qa in q.items():
            pa = np.exp(qa - z)
            for s2, p in transition(pas, s[0], s[1], a, offs, slip).items():
                if s2 in index:
                    P[index[s], index[s2]] += pa * p
    mu0 = np.zeros(len(cells))
    mu0[index[tuple(start)]] = 1.0
    d = np.linalg.solve((np.eye(len(cells)) - gamma * P).T, mu0)
    D = np.zeros((H, W))
    for s, k in index.items():
        D[s] = d[k]
    return D


def random_map(seed, H, W, D, obstacle_frac=0.15, connectivity=8):
    """A random one-hot terrain map with obstacles, and a demonstration on it (a straight
    line, made passable)."""
    rng = np.random.default_rng(seed)
    phi = np.eye(D)[rng.integers(0, D, (H, W))]
    pas = rng.random((H, W)) > obstacle_frac
    return phi, pas, rng


def random_walk_demo(pas, rng, length, connectivity=8):
    """A random path of ``length`` cells through passable cells, goal not revisited."""
    offs = offsets(connectivity)
    H, W = pas.shape
    free = np.argwhere(pas)
    for _ in range(1000):
        s = tuple(free[rng.integers(len(free))])
        path = [s]
        for _ in range(length - 1):
            av = available(pas, path[-1][0], path[-1][1], offs)
            if not av:
                break
            path.append(av[rng.integers(len(av))][1])
        if len(path) == length and path[-1] not in path[:-1]:
            return np.array(path)
    raise RuntimeError("no random walk found")


# ---------------------------------------------------------------------------------------------
# long paths: a direct sparse solve for deterministic, undiscounted moves


def _move_graph(pas, offs):
    """Edges ``(s, s', a)`` of the move graph as flat-index arrays."""
    H, W = pas.shape
    src, dst, act = [], [], []
    for a, (dr, dc) in enumerate(offs):
        for i in range(H):
            for j in range(W):
                r, c = i + dr, j + dc
                if pas[i, j] and 0 <= r < H and 0 <= c < W and pas[r, c]:
                    src.append(i * W + j)
                    dst.append(r * W + c)
                    act.append(a)
    return np.array(src), np.array(dst), np.array(act)


def direct_values(phi, pas, w, beta, c, goal, *, connectivity=8, refine=3):
    """Soft values for deterministic, undiscounted moves by a direct sparse solve (float64).

    Independent of any value iteration: the hard (max-plus) values ``L`` come from Dijkstra
    (edge ``s -> s'`` costs ``-r(s) > 0``), then ``Y = exp(V - L)`` solves the linear system
    ``Y(s) = sum_a exp(r(s) + L(s + o_a) - L(s)) Y(s + o_a)``, ``Y(g) = 1`` (sparse LU with a
    few steps of iterative refinement), and ``V = L + log Y``. Returns ``(V, K)`` with ``V``
    ``-inf`` where unreachable and ``K`` the sparse ``[N, N]`` matrix of the system.
    """
    from scipy.sparse import csr_matrix, identity
    from scipy.sparse.csgraph import dijkstra
    from scipy.sparse.linalg import spsolve

    offs = offsets(connectivity)
    H, W = pas.shape
    N = H * W
    r = (beta * phi @ np.asarray(w, float) - c).ravel()
    src, dst, _ = _move_graph(pas, offs)
    g = goal[0] * W + goal[1]
    keep = src != g
    src, dst = src[keep], dst[keep]
    if np.any(r[src] >= 0):
        raise ValueError("direct_values needs r < 0 on every cell with a move")
    # distances to the goal: run Dijkstra on the reversed graph from the goal
    rev = csr_matrix((-r[src], (dst, src)), shape=(N, N))
    dist = dijkstra(rev, directed=True, indices=g)
    L = -dist
    reach = np.isfinite(L)
    ok = reach[src] & reach[dst]
    src, dst = src[ok], dst[ok]
    K = csr_matrix((np.exp(r[src] + L[dst] - L[src]), (src, dst)), shape=(N, N))
    idx = np.flatnonzero(reach & (np.arange(N) != g))
    A = (identity(N, format="csr") - K)[idx][:, idx].tocsc()
    b = np.asarray(K[idx][:, [g]].todense()).ravel()
    y = spsolve(A, b)
    for _ in range(refine):
        y = y + spsolve(A, b - A @ y)
    V = np.full(N, -np.inf)
    V[g] = 0.0
    V[idx] = L[idx] + np.log(y)
    return V.reshape(H, W), K


def direct_log_likelihood(phi, pas, w, beta, c, cells, *, connectivity=8):
    """``sum_t log pi(a_t | s_t)`` with the values of :func:`direct_values`."""
    offs = offsets(connectivity)
    V, _ = direct_values(phi, pas, w, beta, c, tuple(cells[-1]), connectivity=connectivity)
    r = beta * phi @ np.asarray(w, float) - c
    total = 0.0
    for s, s1 in zip(cells[:-1], cells[1:]):
        i, j = s
        q = [r[i, j] + V[i + dr, j + dc] for _, (dr, dc) in _avail(pas, i, j, offs)]
        total += r[i, j] + V[tuple(s1)] - lse([x for x in q if x > -np.inf])
    return total


def _avail(pas, i, j, offs):
    return [
        (a, o)
        for a, o in enumerate(offs)
        if (a, (i + o[0], j + o[1])) in available(pas, i, j, offs)
    ]


def direct_visitation(phi, pas, w, beta, c, start, goal, *, connectivity=8):
    """Expected state visitation ``D = mu0 (I - P)^{-1}`` (goal excluded) by a sparse solve,
    with the policy of :func:`direct_values`."""
    from scipy.sparse import csr_matrix, identity
    from scipy.sparse.linalg import spsolve

    offs = offsets(connectivity)
    H, W = pas.shape
    N = H * W
    V, _ = direct_values(phi, pas, w, beta, c, goal, connectivity=connectivity)
    r = (beta * phi @ np.asarray(w, float) - c).ravel()
    v = V.ravel()
    src, dst, _ = _move_graph(pas, offs)
    g = goal[0] * W + goal[1]
    ok = (src != g) & np.isfinite(v[src]) & np.isfinite(v[dst])
    src, dst = src[ok], dst[ok]
    P = csr_matrix((np.exp(r[src] + v[dst] - v[src]), (src, dst)), shape=(N, N))
    idx = np.flatnonzero(np.isfinite(v) & (np.arange(N) != g))
    A = (identity(N, format="csr") - P)[idx][:, idx].T.tocsc()
    mu0 = np.zeros(idx.size)
    mu0[np.searchsorted(idx, start[0] * W + start[1])] = 1.0
    d = spsolve(A, mu0)
    d = d + spsolve(A, mu0 - A @ d)
    D = np.zeros(N)
    D[idx] = d
    return D.reshape(H, W)
