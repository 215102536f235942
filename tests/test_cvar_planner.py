"""CVaR planning over the posterior (§11.1): hand-solved maps, brute force, alpha = 1."""

import numpy as np
import pytest
from risk_maps import SUPPORT, brute_cost, entered_dijkstra, two_route_map

import rabrl_jax as rj
from rabrl_jax.nav.cvar_planner import cvar_plan
from rabrl_jax.nav.path_risk import cvar, path_costs


def short_cvar(a):
    return 26.0 if a <= 0.1 else (2.6 + 6.0 * (a - 0.1)) / a


@pytest.mark.parametrize("alpha", [0.05, 0.1, 0.2, 0.4, 0.6, 0.9, 1.0])
def test_two_routes_known_answer(alpha):
    mdp = two_route_map()
    r = cvar_plan(mdp, SUPPORT, (2, 0), (2, 6), alpha=alpha, reference=0.0)
    short = alpha > 0.5
    assert len(r.path) == (7 if short else 11)
    assert tuple(r.path[0]) == (2, 0) and tuple(r.path[-1]) == (2, 6)
    if short:
        assert np.all(r.path[:, 0] == 2)
        np.testing.assert_allclose(r.costs[:, 0], [6.0, 26.0])
        assert r.cvar == pytest.approx(short_cvar(alpha))
        assert r.expected_cost == pytest.approx(8.0)
    else:
        assert not np.any(mdp.features_np[r.path[:, 0], r.path[:, 1], 1] > 0)  # no mud
        np.testing.assert_allclose(r.costs[:, 0], [10.0, 10.0])
        assert r.cvar == pytest.approx(10.0)
    np.testing.assert_allclose(r.costs[:, 1], [0.9, 0.1])
    assert r.lp_bound == pytest.approx(r.objective, abs=1e-7)
    assert r.flow_share == pytest.approx(1.0)


def test_two_routes_lambda_and_reference():
    mdp = two_route_map()
    # the mean alone prefers the short route (8 < 10) even at a risk-averse alpha
    r = cvar_plan(mdp, SUPPORT, (2, 0), (2, 6), alpha=0.05, lam=1.0, reference=0.0)
    assert len(r.path) == 7 and r.objective == pytest.approx(8.0)
    # lam = 0.5 at alpha = 0.05: short 0.5 * 8 + 0.5 * 26 = 17 > 10
    r = cvar_plan(mdp, SUPPORT, (2, 0), (2, 6), alpha=0.05, lam=0.5, reference=0.0)
    assert len(r.path) == 11 and r.objective == pytest.approx(10.0)
    # the default reference is the largest reward of any support vector: 0 here
    d = cvar_plan(mdp, SUPPORT, (2, 0), (2, 6), alpha=0.2)
    assert d.reference == 0.0 and len(d.path) == 11


def simple_paths(pas, start, goal, offsets):
    H, W = pas.shape
    out, path, seen = [], [start], {start}

    def dfs(v):
        if v == goal:
            out.append(np.array(path))
            return
        for dr, dc in offsets:
            u = (v[0] + dr, v[1] + dc)
            if 0 <= u[0] < H and 0 <= u[1] < W and pas[u] and u not in seen:
                seen.add(u)
                path.append(u)
                dfs(u)
                path.pop()
                seen.remove(u)

    dfs(start)
    return out


def _entered_costs(feat, w, paths, ref):
    """``[P, K]``: :func:`risk_maps.brute_cost` of every path under every weight vector, from
    a table of each cell's cost per vector (``max(ref - phi . w, 0) + 1``, ``[H, W, K]``)."""
    cell = np.maximum(ref - feat @ w.T, 0.0) + 1.0
    out = np.empty((len(paths), len(w)))
    for i, q in enumerate(paths):
        q = np.asarray(q)
        length = np.hypot(*np.diff(q, axis=0).T)  # [T]
        out[i] = length @ cell[q[1:, 0], q[1:, 1]]  # each move: length x cost(cell entered)
    return out


@pytest.mark.parametrize(
    "seed", [0, 1, pytest.param(2, marks=pytest.mark.slow), 3]
)  # 2: one-hot features and the default reference, as seed 0
def test_brute_force_over_all_simple_paths(seed):
    rng = np.random.default_rng(seed)
    H, W = 3, 4
    feat = (
        rng.dirichlet(np.ones(3), size=(H, W))
        if seed % 2
        else np.eye(3)[rng.integers(0, 3, (H, W))]
    )
    mdp = rj.GridMDP(feat)
    K = 5
    w = rng.choice([-3.0, -1.0, 0.0, 1.0], size=(K, 3))
    p = rng.dirichlet(np.ones(K))
    ref = 0.5 if seed == 3 else None  # seed 3: clipped costmaps (the indicator basis)
    paths = simple_paths(mdp.passable_np, (0, 0), (H - 1, W - 1), mdp.offsets)
    assert len(paths) == 2922
    r_ref = cvar_plan(mdp, (w, p), (0, 0), (H - 1, W - 1), reference=ref).reference
    C = _entered_costs(feat, w, paths, r_ref)  # [P, K]
    for q in paths[:: len(paths) // 7]:  # the plain loop of risk_maps on some of the paths
        want = [brute_cost(feat, wk, q, r_ref) for wk in w]
        np.testing.assert_allclose(_entered_costs(feat, w, [q], r_ref)[0], want, rtol=1e-12)
    mean = C @ p  # [P]
    for alpha in (0.1, 0.5, 1.0):
        tail = np.array([cvar(c, p, alpha) for c in C])  # [P], shared by both lam
        for lam in (0.0, 0.5):
            best = min(lam * m + (1 - lam) * t for m, t in zip(mean, tail, strict=True))
            exact = cvar_plan(mdp, (w, p), (0, 0), (H - 1, W - 1), alpha=alpha, lam=lam,
                              reference=ref, integer=True)  # fmt: skip
            assert exact.objective == pytest.approx(best, rel=1e-9)
            lp = cvar_plan(mdp, (w, p), (0, 0), (H - 1, W - 1), alpha=alpha, lam=lam, reference=ref)
            assert lp.lp_bound <= best + 1e-7
            # column generation (the default) and the full flow LP agree on the LP optimum
            flows = cvar_plan(mdp, (w, p), (0, 0), (H - 1, W - 1), alpha=alpha, lam=lam,
                              reference=ref, method="flows")  # fmt: skip
            assert flows.lp_bound == pytest.approx(lp.lp_bound, rel=1e-7, abs=1e-9)
            assert flows.lp_bound <= best + 1e-7 and flows.objective >= best - 1e-7
            assert lp.objective >= best - 1e-7
            # the reported costs are the path's exact costs under every support vector
            i = [k for k, q in enumerate(paths) if np.array_equal(q, lp.path)]
            assert len(i) == 1
            mine = [brute_cost(feat, wk, lp.path, r_ref) for wk in lp.weights]  # support order
            np.testing.assert_allclose(lp.costs[:, 0], mine, rtol=1e-9)
            if lp.flow_share > 1 - 1e-6:
                assert lp.objective == pytest.approx(best, rel=1e-7)


def test_alpha_one_is_the_mean_weight_costmap_plan():
    rng = np.random.default_rng(3)
    H, W = 14, 17
    feat = np.eye(3)[rng.integers(0, 3, (H, W))]
    pas = rng.random((H, W)) > 0.15
    pas[0, 0] = pas[H - 1, W - 1] = True
    mdp = rj.GridMDP(feat, pas)
    w = rng.choice([-2.0, -1.0, 0.0, 1.0], size=(12, 3))
    p = rng.dirichlet(np.ones(12))
    ref = 1.0
    mean_cost = rj.costmap(mdp, p @ w, c_min=1.0, reference=ref)  # linear: mean of costmaps
    # the project's planner (endpoint-mean move cost) and the same convention here
    planned = rj.plan(mean_cost, (0, 0), (H - 1, W - 1))
    r = cvar_plan(mdp, (w, p), (0, 0), (H - 1, W - 1), alpha=1.0, reference=ref, move_cost="mean")
    assert r.expected_cost == pytest.approx(rj.path_cost(mean_cost, planned), rel=1e-9)
    assert r.expected_cost == pytest.approx(rj.path_cost(mean_cost, r.path), rel=1e-9)
    # the §11.1 convention against a Dijkstra on the entered-cell graph
    r = cvar_plan(mdp, (w, p), (0, 0), (H - 1, W - 1), alpha=1.0, reference=ref)
    best = entered_dijkstra(mean_cost, (0, 0), (H - 1, W - 1), mdp.offsets)
    assert r.expected_cost == pytest.approx(best, rel=1e-9)
    assert r.cvar == pytest.approx(r.expected_cost)


def test_posterior_and_mcmc_inputs():
    labels = np.zeros((8, 10), int)
    labels[3, :] = 1
    labels[5:, 4:7] = 2
    mdp = rj.GridMDP(np.eye(3)[labels])
    demo = rj.Demonstration([(3, c) for c in range(10)])
    space = rj.RewardSpace([-2.0, -1.0, 0.0, 1.0], 3)
    post = rj.discrete_posterior(mdp, [demo], space, beta=0.5, prior=rj.priors.modified_uniform())
    sup = post.support()
    assert sup.dropped_mass <= 1e-9
    assert sup.prob.sum() == pytest.approx(1.0)
    r = cvar_plan(mdp, post, (7, 0), (7, 9), alpha=0.2)
    assert r.reference == pytest.approx(1.0)
    assert r.costs.shape == (sup.prob.size, 2)
    assert r.dropped_mass == sup.dropped_mass
    # each plan is optimal for its own criterion (both LP solutions are single paths here)
    m = cvar_plan(mdp, post, (7, 0), (7, 9), alpha=1.0)
    assert r.flow_share == pytest.approx(1.0) and m.flow_share == pytest.approx(1.0)
    assert r.cvar <= cvar(m.costs[:, 0], m.costs[:, 1], 0.2) + 1e-9
    assert m.expected_cost <= r.expected_cost + 1e-9
    np.testing.assert_allclose(r.costs[:, 0], path_costs(mdp, sup.weights, r.path))

    from rabrl_jax.engine.mcmc import MCMCResult

    samples = np.array([[0.0, 1.0, -2.0], [0.0, 1.0, -2.0], [-1.0, 1.0, 0.5]])
    res = MCMCResult.from_samples(samples)
    s = res.support()
    np.testing.assert_allclose(s.prob, [2 / 3, 1 / 3])
    m = cvar_plan(mdp, res, (7, 0), (7, 9), alpha=0.5)
    np.testing.assert_allclose(m.costs[:, 1], [2 / 3, 1 / 3])


def test_plan_errors():
    mdp = two_route_map()
    with pytest.raises(ValueError, match="start must be a \\(row, col\\) pair of integers"):
        cvar_plan(mdp, SUPPORT, (2.9, 0), (2, 6))  # not truncated to (2, 0)
    with pytest.raises(ValueError, match="goal must be a \\(row, col\\) pair of integers"):
        cvar_plan(mdp, SUPPORT, (2, 0), (2, np.nan))
    with pytest.raises(ValueError, match="alpha"):
        cvar_plan(mdp, SUPPORT, (2, 0), (2, 6), alpha=0.0)
    with pytest.raises(ValueError, match="method"):
        cvar_plan(mdp, SUPPORT, (2, 0), (2, 6), method="simplex")
    with pytest.raises(ValueError, match="lam"):
        cvar_plan(mdp, SUPPORT, (2, 0), (2, 6), lam=1.5)
    with pytest.raises(ValueError, match="obstacle"):
        cvar_plan(mdp, SUPPORT, (1, 1), (2, 6))
    with pytest.raises(ValueError, match="off the"):
        cvar_plan(mdp, SUPPORT, (2, 0), (9, 6))
    cut = rj.GridMDP(mdp.features_np, mdp.passable_np & (np.arange(7)[None] != 3), connectivity=4)
    with pytest.raises(ValueError, match="cannot be reached"):
        cvar_plan(cut, SUPPORT, (2, 0), (2, 6))
    with pytest.raises(ValueError, match="features"):
        cvar_plan(mdp, (np.zeros((2, 3)), np.ones(2)), (2, 0), (2, 6))
    with pytest.raises(ValueError, match="several betas"):
        space = rj.RewardSpace([-1.0, 0.0, 1.0], 2)
        demo = rj.Demonstration([(2, c) for c in range(7)])
        post = rj.discrete_posterior(mdp, [demo], space, beta=[0.3, 0.5], prior=rj.priors.uniform())
        cvar_plan(mdp, post, (2, 0), (2, 6))


def test_unknown_cells_cost_as_the_costmap_says():
    """Cells perception never observed cost max(R_ref - min(w_k), 0) + c_min under each support
    vector (rabrl_jax.costmap with unknown=); alpha = 1 is the shortest path on the mean of
    those costmaps (not linear in w: min(w_k) differs between vectors)."""
    rng = np.random.default_rng(5)
    H, W = 9, 11
    feat = np.eye(3)[rng.integers(0, 3, (H, W))]
    unknown = np.zeros((H, W), bool)
    unknown[2:7, 4:7] = True
    feat[unknown] = 0.0
    mdp = rj.GridMDP(feat)
    w = rng.choice([-2.0, -1.0, 0.0, 1.0], size=(6, 3))
    p = rng.dirichlet(np.ones(6))
    ref = 1.0
    maps = np.stack([rj.costmap(mdp, wk, reference=ref, unknown=unknown) for wk in w])
    path = np.array([(4, c) for c in range(W)])
    mine = path_costs(mdp, w, path, reference=ref, unknown=unknown)
    loop = [sum(maps[k][r, c] for r, c in path[1:]) for k in range(len(w))]
    np.testing.assert_allclose(mine, loop, rtol=1e-12)
    res = cvar_plan(mdp, (w, p), (4, 0), (4, W - 1), alpha=1.0, reference=ref, unknown=unknown)
    best = entered_dijkstra(np.tensordot(p, maps, 1), (4, 0), (4, W - 1), mdp.offsets)
    assert res.expected_cost == pytest.approx(best, rel=1e-9)
    for meth in ("columns", "flows"):  # and the risk-averse plan: the same optimum both ways
        r = cvar_plan(mdp, (w, p), (4, 0), (4, W - 1), alpha=0.2, reference=ref, unknown=unknown,
                      method=meth)  # fmt: skip
        np.testing.assert_allclose(
            r.costs[:, 0], path_costs(mdp, r.weights, r.path, reference=ref, unknown=unknown)
        )
    with pytest.raises(ValueError, match="unknown"):
        cvar_plan(mdp, (w, p), (4, 0), (4, 10), unknown=np.ones((2, 2), bool))
