"""Engine vs the plain numpy reference, hand-solved MDPs, gradients (§1-2)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference as ref

import rabrl_jax as rj
from rabrl_jax.engine.mdp import SolverOptions

DTYPES = [(jnp.float32, 1e-4), (jnp.float64, 1e-9)]

SLOW = pytest.mark.slow
"""float32 runs on one case per solver family in the default run (each dtype, solver and
connectivity compiles programs of its own); float64 covers every case."""


def _setup(seed, connectivity=8, H=6, W=7, D=3, length=6):
    phi, pas, rng = ref.random_map(seed, H, W, D)
    cells = ref.random_walk_demo(pas, rng, length, connectivity)
    w = rng.choice([-2.0, -1.0, 0.0, 1.0], D)
    return phi, pas, cells, w


@pytest.mark.parametrize(
    "dtype,rtol,connectivity",
    [
        (jnp.float32, 1e-4, 8),
        (jnp.float64, 1e-9, 8),
        pytest.param(jnp.float32, 1e-4, 4, marks=SLOW),  # float32: 8; 4 moves: float64
        (jnp.float64, 1e-9, 4),
    ],
)
@pytest.mark.parametrize("seed", [0, 1])
def test_values_and_likelihood_match_reference(dtype, rtol, connectivity, seed):
    phi, pas, cells, w = _setup(seed, connectivity)
    beta, c = 0.7, 3.0
    goal = tuple(cells[-1])
    mdp = rj.GridMDP(phi, pas, connectivity, dtype=dtype)
    res = rj.soft_values(mdp, goal, w, beta=beta, step_cost=c)
    assert bool(res.converged)
    v = np.asarray(res.values, np.float64)
    v_ref = ref.values(phi, pas, w, beta, c, goal, connectivity=connectivity)
    np.testing.assert_array_equal(np.isfinite(v), np.isfinite(v_ref))
    fin = np.isfinite(v_ref)
    np.testing.assert_allclose(v[fin], v_ref[fin], rtol=rtol, atol=rtol)
    ll = float(rj.log_likelihood(mdp, rj.Demonstration(cells), w, beta=beta, step_cost=c))
    ll_ref = ref.demo_log_likelihood(
        phi, pas, w, beta, c, cells, connectivity=connectivity, V=v_ref
    )
    np.testing.assert_allclose(ll, ll_ref, rtol=rtol, atol=rtol)


@SLOW  # slip and discount each against the reference in the default run: the case below
@pytest.mark.parametrize("dtype,rtol", DTYPES)
@pytest.mark.parametrize("kw", [dict(slip=0.2), dict(gamma=0.9)], ids=str)
def test_slip_or_discount_matches_reference(dtype, rtol, kw):
    """Slip alone and discount alone; the default run checks them together (slip 0.1,
    discount 0.95, each dtype: :func:`test_slip_and_discount_match_reference`), each alone
    programs of their own (1.2-1.9 CPU-s each)."""
    _check_slip_and_discount(dtype, rtol, kw)


@pytest.mark.parametrize("dtype,rtol", DTYPES)
def test_slip_and_discount_match_reference(dtype, rtol):
    _check_slip_and_discount(dtype, rtol, dict(slip=0.1, gamma=0.95))


def _check_slip_and_discount(dtype, rtol, kw):
    phi, pas, cells, w = _setup(3)
    beta, c = 0.5, 3.0
    slip, gamma = kw.get("slip", 0.0), kw.get("gamma", 1.0)
    mdp = rj.GridMDP(phi, pas, slip=slip, dtype=dtype)
    opts = SolverOptions(discount=gamma)
    goal = tuple(cells[-1])
    v = np.asarray(rj.soft_values(mdp, goal, w, beta=beta, step_cost=c, options=opts).values)
    v_ref = ref.values(phi, pas, w, beta, c, goal, slip=slip, gamma=gamma)
    fin = np.isfinite(v_ref)
    np.testing.assert_allclose(v[fin], v_ref[fin], rtol=rtol, atol=rtol)
    ll = float(rj.log_likelihood(mdp, [cells], w, beta=beta, step_cost=c, options=opts))
    ll_ref = ref.demo_log_likelihood(phi, pas, w, beta, c, cells, slip=slip, gamma=gamma, V=v_ref)
    np.testing.assert_allclose(ll, ll_ref, rtol=rtol, atol=rtol)


def test_finite_horizon_matches_reference():
    phi, pas, cells, w = _setup(4)
    mdp = rj.GridMDP(phi, pas, dtype=jnp.float64)
    T = 9
    opts = SolverOptions(horizon=T)
    goal = tuple(cells[-1])
    v = np.asarray(rj.soft_values(mdp, goal, w, beta=0.5, step_cost=1.0, options=opts).values)
    v_ref = ref.values(phi, pas, w, 0.5, 1.0, goal, horizon=T)
    np.testing.assert_array_equal(np.isfinite(v), np.isfinite(v_ref))
    fin = np.isfinite(v_ref)
    np.testing.assert_allclose(v[fin], v_ref[fin], rtol=1e-10)
    ll = float(rj.log_likelihood(mdp, [cells], w, beta=0.5, step_cost=1.0, options=opts))
    ll_ref = ref.demo_log_likelihood(phi, pas, w, 0.5, 1.0, cells, horizon=T, V=v_ref)
    np.testing.assert_allclose(ll, ll_ref, rtol=1e-10)


def test_corridor_by_hand():
    """1x3 corridor [s0, s1, g], zero features, step cost 1: r = -1.

    V(1) = r - log(1 - e^{2r}), V(0) = 2r - log(1 - e^{2r}); the demonstration s0 -> s1 -> g
    has log-likelihood log pi(right | s1) = r - V(1) = log(1 - e^{2r})."""
    mdp = rj.GridMDP(np.zeros((1, 3, 1)), dtype=jnp.float64)
    res = rj.soft_values(mdp, (0, 2), [0.0], beta=1.0, step_cost=1.0)
    r = -1.0
    expect = [2 * r - math.log(1 - math.exp(2 * r)), r - math.log(1 - math.exp(2 * r)), 0.0]
    np.testing.assert_allclose(np.asarray(res.values)[0], expect, rtol=1e-10)
    ll = rj.log_likelihood(mdp, [[(0, 0), (0, 1), (0, 2)]], [0.0], beta=1.0, step_cost=1.0)
    np.testing.assert_allclose(float(ll), math.log(1 - math.exp(-2.0)), rtol=1e-10)


def test_two_by_two_by_hand():
    """2x2, 8-connected, goal (0, 0), r = -2 everywhere: with q = e^r, every other cell has
    e^V = q / (1 - 2q) (from x = q(1 + x + y), y = q(1 + 2x))."""
    mdp = rj.GridMDP(np.zeros((2, 2, 1)), dtype=jnp.float64)
    v = np.asarray(rj.soft_values(mdp, (0, 0), [0.0], beta=1.0, step_cost=2.0).values)
    q = math.exp(-2.0)
    a = math.log(q / (1 - 2 * q))
    np.testing.assert_allclose(v, [[0.0, a], [a, a]], rtol=1e-10)


def test_unreachable_cells_are_minus_inf():
    pas = np.ones((3, 5), bool)
    pas[:, 2] = False  # a wall cuts the map in two
    mdp = rj.GridMDP(np.zeros((3, 5, 1)), pas)
    v = np.asarray(rj.soft_values(mdp, (0, 0), [0.0], beta=1.0, step_cost=3.0).values)
    assert np.all(np.isneginf(v[:, 2:])) and np.all(np.isfinite(v[:, :2]))
    assert not np.any(np.isnan(v))


@pytest.mark.parametrize("slip", [0.0, 0.2])
def test_visitation_matches_linear_solve(slip):
    phi, pas, cells, w = _setup(5)
    mdp = rj.GridMDP(phi, pas, slip=slip, dtype=jnp.float64)
    demo = rj.Demonstration(cells)
    d = np.asarray(rj.state_visitation(mdp, demo, w, beta=0.6, step_cost=3.0))
    d_ref = ref.visitation(phi, pas, w, 0.6, 3.0, cells[0], tuple(cells[-1]), slip=slip)
    np.testing.assert_allclose(d, d_ref, rtol=1e-8, atol=1e-10)
    efc = np.asarray(rj.expected_feature_counts(mdp, demo, w, beta=0.6, step_cost=3.0))
    np.testing.assert_allclose(efc, np.einsum("hw,hwd->d", d_ref, phi), rtol=1e-8)
    assert d[tuple(cells[-1])] == 0.0  # the goal is not counted


@pytest.mark.parametrize("jit", [False, True])
def test_gradient_is_feature_matching_and_matches_finite_differences(jit):
    phi, pas, cells, w = _setup(6, length=7)
    mdp = rj.GridMDP(phi, pas, dtype=jnp.float64)
    beta, c = 0.8, 3.0
    demo = rj.Demonstration(cells)

    def f(theta):  # the log-likelihood as a function of theta = beta * w
        return rj.log_likelihood(mdp, demo, theta / beta, beta=beta, step_cost=c)

    g = jax.jit(jax.grad(f)) if jit else jax.grad(f)
    grad = np.asarray(g(jnp.asarray(beta * w)))
    emp = phi[cells[:-1, 0], cells[:-1, 1]].sum(0)  # goal excluded
    efc = np.asarray(rj.expected_feature_counts(mdp, demo, w, beta=beta, step_cost=c))
    np.testing.assert_allclose(grad, emp - efc, rtol=1e-7, atol=1e-9)
    h = 1e-5
    fd = [(float(f(beta * w + h * e)) - float(f(beta * w - h * e))) / (2 * h) for e in np.eye(3)]
    np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize(
    "kw", [pytest.param(dict(slip=0.15), marks=pytest.mark.slow), dict(gamma=0.9)], ids=str
)  # slip: ~30 CPU-s; the log-space solver's gradient is checked with the discount
def test_gradient_with_slip_or_discount_matches_finite_differences(kw):
    phi, pas, cells, w = _setup(7)
    mdp = rj.GridMDP(phi, pas, slip=kw.get("slip", 0.0), dtype=jnp.float64)
    opts = SolverOptions(discount=kw.get("gamma", 1.0))
    demos = [rj.Demonstration(cells), rj.Demonstration(cells[1:])]

    def f(wv):
        return rj.log_likelihood(mdp, demos, wv, beta=0.5, step_cost=3.0, options=opts)

    grad = np.asarray(jax.grad(f)(jnp.asarray(w)))
    h = 1e-5
    fd = [(float(f(w + h * e)) - float(f(w - h * e))) / (2 * h) for e in np.eye(3)]
    np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-7)


def test_batched_weights_and_jit_agree():
    phi, pas, cells, _ = _setup(8)
    mdp = rj.GridMDP(phi, pas, dtype=jnp.float64)
    ws = np.array([[-1.0, 0.0, 1.0], [0.5, -2.0, 0.0], [0.0, 0.0, 0.0]])
    batch = np.asarray(rj.log_likelihood(mdp, [cells], ws, beta=0.5, step_cost=3.0))
    each = [float(rj.log_likelihood(mdp, [cells], w, beta=0.5, step_cost=3.0)) for w in ws]
    jitted = jax.jit(lambda w: rj.log_likelihood(mdp, [cells], w, beta=0.5, step_cost=3.0))
    np.testing.assert_allclose(batch, each, rtol=1e-12)
    np.testing.assert_allclose(float(jitted(jnp.asarray(ws[1]))), each[1], rtol=1e-12)


def test_large_rewards_do_not_overflow():
    """Rewards far from 0 (large beta * w) stay finite in the scaled solver."""
    phi, pas, cells, _ = _setup(9)
    mdp = rj.GridMDP(phi, pas, dtype=jnp.float32)
    w = np.array([-60.0, 0.0, 10.0])
    v = np.asarray(rj.soft_values(mdp, tuple(cells[-1]), w, beta=1.0, step_cost=13.0).values)
    v_ref = ref.values(phi, pas, w, 1.0, 13.0, tuple(cells[-1]))
    fin = np.isfinite(v_ref)
    assert not np.any(np.isnan(v))
    np.testing.assert_allclose(v[fin], v_ref[fin], rtol=1e-4)


def test_nonconvergence_is_reported():
    mdp = rj.GridMDP(np.ones((8, 8, 1)))
    # step cost below the bound: positive soft value per step, value iteration diverges
    for method in ("auto", "log"):
        with pytest.warns(RuntimeWarning, match="did not converge"):
            res = rj.soft_values(
                mdp,
                (0, 0),
                [1.0],
                beta=1.0,
                step_cost=0.0,
                options=SolverOptions(max_iters=200, method=method),
            )
        assert not bool(res.converged)


def test_cap_follows_the_map():
    """The derived cap is cap_factor x the longest shortest path + CAP_MARGIN; bad options
    are rejected."""
    from rabrl_jax.engine import mdp as M

    pas = np.ones((1, 40), bool)
    mdp = rj.GridMDP(np.zeros((1, 40, 1)), pas)
    search = jax.jit(  # one program, as in the solvers (op by op: one per operation)
        lambda goals, dyn, st: M.goal_reach(M.goal_masks(goals, (1, 40))[0], dyn, st),
        static_argnums=2,
    )
    reach, dist, d_max = jax.device_get(search(np.array([[0, 39]]), mdp.dynamics, mdp.static()))
    assert int(d_max) == 39 and int(dist[0, 0]) == 39 and bool(reach.all())
    st = mdp.static(SolverOptions(cap_factor=2.0))
    assert st.cap_factor == 2.0 and mdp.static(SolverOptions(max_iters=7)).cap_factor == 0.0
    # step cost below the bound: never converges, stops at 2 * 39 + CAP_MARGIN (block-rounded)
    with pytest.warns(RuntimeWarning, match="did not converge"):
        res = rj.soft_values(
            mdp, (0, 39), [0.0], beta=1.0, step_cost=0.1, options=SolverOptions(cap_factor=2.0)
        )
    assert 2 * 39 + M.CAP_MARGIN <= int(res.num_iters) < 2 * 39 + M.CAP_MARGIN + M.SCALED_BLOCK
    with pytest.raises(ValueError, match="method"):
        SolverOptions(method="fast")
    with pytest.raises(ValueError, match="cap_factor"):
        SolverOptions(cap_factor=0.5)


@pytest.mark.parametrize("connectivity", [4, 8])
def test_goal_reach_host_matches_a_graph_search(connectivity):
    """The host breadth-first search of every goal on the bucketed map (batched solves take it
    once) equals the shortest move counts of a graph search on the unpadded map's move edges,
    unreachable cells included (no program compiled: the solvers' own search is checked
    against hand counts in test_cap_follows_the_map)."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import shortest_path

    from rabrl_jax.engine import mdp as M

    rng = np.random.default_rng(3)
    pas = rng.random((9, 11)) > 0.3
    goals = np.argwhere(pas)[[0, 7, -1]]
    mdp = rj.GridMDP(np.ones((9, 11, 1)), pas, connectivity)
    reach, dist, d_max = mdp.goal_reach(goals)
    assert reach.shape == (3,) + mdp.bucket_shape == (3, 12, 12)
    reach, dist = reach[:, :9, :11], dist[:, :9, :11]  # the padding cells reach nothing
    tail, head, _ = M.move_edges(pas, mdp.offsets)
    graph = csr_matrix((np.ones(tail.size), (tail, head)), shape=(pas.size,) * 2)
    for g, (r, c) in enumerate(goals):
        d = shortest_path(graph.T, unweighted=True, indices=r * 11 + c).reshape(9, 11)
        np.testing.assert_array_equal(reach[g], np.isfinite(d))
        np.testing.assert_array_equal(dist[g], np.where(np.isfinite(d), d, 0))
        assert d_max[g] == np.max(d[np.isfinite(d)])
    full = mdp.goal_reach(goals)[0]
    assert not full[:, 9:].any() and not full[:, :, 11:].any()
    kept = mdp.goal_reach(goals)  # the same goals again: the searches kept, read-only
    assert all(a is b and not a.flags.writeable for a, b in zip(kept, mdp.goal_reach(goals)))
    np.testing.assert_array_equal(mdp.goal_reach(goals[::-1])[1], kept[1][::-1])


@pytest.mark.parametrize("connectivity", [4, 8])
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("search", ["whole arrays", "graph search"])
def test_longest_path_and_bfs_match_a_graph_search(connectivity, seed, search, monkeypatch):
    """The host breadth-first searches (numpy, all sources at once, level by level; or, for
    large maps, scipy's graph search) equal scipy's unweighted shortest paths on random maps
    with walls (a wall as a source reaches nothing), and the map's double-sweep estimate of its
    longest shortest path is scipy's double sweep (no program compiled)."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import shortest_path

    from rabrl_jax.engine import mdp as M
    from rabrl_jax.engine.mdp import solver
    from rabrl_jax.engine.mdp.solver import bfs_distances

    if search == "graph search":
        monkeypatch.setattr(solver, "BFS_DENSE_CELLS", 0)

    rng = np.random.default_rng(seed)
    pas = rng.random((13, 17)) > 0.35
    mdp = rj.GridMDP(np.ones((13, 17, 1)), pas, connectivity)
    tail, head, _ = M.move_edges(pas, mdp.offsets)
    graph = csr_matrix((np.ones(tail.size), (tail, head)), shape=(pas.size,) * 2)
    sources = [0, *np.flatnonzero(pas.ravel())[[0, 5, -1]], *np.flatnonzero(~pas.ravel())[:1]]
    masks = np.zeros((len(sources), pas.size), bool)
    masks[np.arange(len(sources)), sources] = True
    moves = M.reach_graph(M.available_moves(pas, mdp.offsets), mdp.offsets)
    ours = bfs_distances(moves, masks.reshape(-1, 13, 17)).reshape(len(sources), -1)
    for g, source in enumerate(sources):
        d = shortest_path(graph, unweighted=True, indices=int(source))
        np.testing.assert_array_equal(ours[g], np.where(np.isfinite(d), d, -1))
    start = int(np.flatnonzero(pas.ravel())[0])
    for _ in range(2):
        d = shortest_path(graph, unweighted=True, indices=start)
        d[~np.isfinite(d)] = -1
        start = int(np.argmax(d))
    assert mdp.longest_path == int(d.max())


# ---------------------------------------------------------------------------------------------
# bad input


def test_feature_errors():
    with pytest.raises(ValueError, match="rank 3"):
        rj.GridMDP(np.zeros((4, 4)))
    bad = np.zeros((4, 4, 2))
    bad[1, 2, 0] = np.nan
    with pytest.raises(ValueError, match="NaN or inf.*row 1, col 2"):
        rj.GridMDP(bad)
    bad[1, 2, 0] = np.inf
    with pytest.raises(ValueError, match="NaN or inf"):
        rj.GridMDP(bad)
    with pytest.raises(ValueError, match="passable must have shape"):
        rj.GridMDP(np.zeros((4, 4, 2)), np.ones((4, 5), bool))
    with pytest.raises(ValueError, match="connectivity"):
        rj.GridMDP(np.zeros((4, 4, 2)), connectivity=6)
    with pytest.raises(ValueError, match="slip"):
        rj.GridMDP(np.zeros((4, 4, 2)), slip=1.0)
    with pytest.raises(ValueError, match="no passable cell"):
        rj.GridMDP(np.zeros((4, 4, 2)), np.zeros((4, 4), bool))


def test_demonstration_errors():
    pas = np.ones((5, 5), bool)
    pas[2, 2] = False
    mdp = rj.GridMDP(np.zeros((5, 5, 1)), pas)
    kw = dict(beta=1.0, step_cost=3.0)
    with pytest.raises(ValueError, match="at least 2 cells"):
        rj.Demonstration([(0, 0)])
    with pytest.raises(ValueError, match="at least 2 cells"):
        rj.Demonstration(np.zeros((0, 2), int))
    with pytest.raises(ValueError, match=r"shape \[T, 2\]"):
        rj.Demonstration([1, 2, 3])
    with pytest.raises(ValueError, match="goal .* visited before the end"):
        rj.Demonstration([(0, 0), (0, 1), (0, 0), (0, 1)])
    with pytest.raises(ValueError, match="demonstration 1: cell 1 .* off the 5x5 map"):
        rj.log_likelihood(mdp, [[(0, 0), (0, 1)], [(0, 0), (-1, 0)]], [0.0], **kw)
    with pytest.raises(ValueError, match="demonstration 0: cell 2 .* impassable"):
        rj.log_likelihood(mdp, [[(0, 0), (1, 1), (2, 2), (3, 3)]], [0.0], **kw)
    with pytest.raises(ValueError, match="step 0 .* not a move to a neighbour"):
        rj.log_likelihood(mdp, [[(0, 0), (0, 2)]], [0.0], **kw)
    mdp4 = rj.GridMDP(np.zeros((5, 5, 1)), connectivity=4)
    with pytest.raises(ValueError, match="4-connectivity"):
        rj.log_likelihood(mdp4, [[(0, 0), (1, 1)]], [0.0], **kw)
    with pytest.raises(ValueError, match=r"cell 1 \(0, 0\) repeats cell 0: .*drop the repeat"):
        rj.log_likelihood(mdp, [[(0, 0), (0, 0), (0, 1)]], [0.0], **kw)


@pytest.mark.parametrize("connectivity", [4, 8])
def test_step_actions_are_the_action_indices(connectivity):
    """The vectorised move lookup gives :meth:`GridMDP.action_index` of every step (``-1``
    for a step that is not a move: a jump, no move, a diagonal under 4-connectivity)."""
    mdp = rj.GridMDP(np.zeros((9, 9, 1)), connectivity=connectivity)
    cells = np.random.default_rng(connectivity).integers(0, 9, (400, 2))
    cells[1::2] = cells[::2] + np.random.default_rng(1).integers(-2, 3, (200, 2))
    want = [mdp.action_index(s) for s in np.diff(cells, axis=0)]
    got = mdp.step_actions(cells)
    assert got.dtype == np.int32
    np.testing.assert_array_equal(got, want)
    assert (got == -1).any() and (got >= 0).sum() > 30


def test_parameter_errors():
    mdp = rj.GridMDP(np.zeros((3, 3, 2)))
    demo = [(0, 0), (1, 1)]
    with pytest.raises(ValueError, match="beta"):
        rj.log_likelihood(mdp, [demo], [0.0, 0.0], beta=-0.1, step_cost=3.0)
    with pytest.raises(ValueError, match="step_cost is required"):
        rj.log_likelihood(mdp, [demo], [0.0, 0.0], beta=0.1, step_cost=None)
    with pytest.raises(ValueError, match=r"weights must have shape \[D\]"):
        rj.log_likelihood(mdp, [demo], [0.0, 0.0, 0.0], beta=0.1, step_cost=3.0)
    with pytest.raises(ValueError, match="NaN"):
        rj.log_likelihood(mdp, [demo], [np.nan, 0.0], beta=0.1, step_cost=3.0)
    with pytest.raises(ValueError, match="discount"):
        SolverOptions(discount=0.0)
    with pytest.raises(ValueError, match="horizon"):
        SolverOptions(horizon=0)


def test_bounded_memo_keeps_the_last_keys_it_made():
    from rabrl_jax.engine.mdp.grid import bounded_memo

    memo, made = {}, []

    def get(k):
        return bounded_memo(memo, k, 2, lambda: made.append(k) or k * 10)

    assert [get(k) for k in (1, 2, 1, 3, 1, 2)] == [10, 20, 10, 30, 10, 20]
    # 1 and 2 made; 1 found; 3 drops 1 (the oldest made); 1 made again, dropping 2; 2 again
    assert made == [1, 2, 3, 1, 2] and list(memo) == [1, 2]


@pytest.mark.parametrize(("connectivity", "slip"), [(4, 0.0), (8, 0.0), (8, 0.2)])
def test_demo_step_terms_against_the_reference(connectivity, slip):
    """``sum_t log pi(a_t | s_t)`` from given values (random, not a fixed point) and its
    rounding bound, against the plain loop of tests/reference.py, on a map with obstacles
    padded to its bucket (the lookups by flat index must land on the right cells)."""
    from rabrl_jax.engine import mdp as M
    from rabrl_jax.engine.mdp.likelihood import demo_step_terms

    rng = np.random.default_rng(connectivity + int(10 * slip))
    H, W = 7, 5
    phi = np.eye(3)[rng.integers(0, 3, (H, W))]
    pas = np.ones((H, W), bool)
    pas[[1, 4, 5], [3, 1, 4]] = False
    cells = np.array([(0, 0), (1, 0), (2, 1), (3, 1), (3, 2), (4, 2), (5, 2), (6, 3)])
    if connectivity == 4:
        cells = np.array([(0, 0), (1, 0), (2, 0), (2, 1), (3, 1), (3, 2), (4, 2), (5, 2)])
    mdp = rj.GridMDP(phi, pas, connectivity, slip=slip, dtype=jnp.float64)
    Hb, Wb = mdp.bucket_shape
    V = np.where(pas, -rng.uniform(0.5, 20.0, (H, W)), -np.inf)
    V[tuple(cells[-1])] = 0.0
    w, beta, c = np.array([-0.4, 0.3, 0.1]), 0.7, 1.5
    r = beta * phi @ w - c
    values = np.full((Hb, Wb), M.NEG)
    values[:H, :W] = np.where(pas, V, M.NEG)
    reward = np.zeros((Hb, Wb))
    reward[:H, :W] = r
    arrays = M.pad_demo_arrays(M.demo_arrays(mdp, [rj.Demonstration(cells)]))
    st = mdp.solve_spec(mdp.static())
    ll, rounding = jax.jit(demo_step_terms, static_argnums=(6,))(
        jnp.asarray(values), jnp.asarray(reward), arrays.cells[0], arrays.actions[0],
        arrays.step_mask[0], mdp.solve_dynamics, st,
    )  # fmt: skip
    want = ref.demo_log_likelihood(
        phi, pas, w, beta, c, cells, connectivity=connectivity, slip=slip, V=V
    )
    np.testing.assert_allclose(float(ll), want, rtol=1e-12)
    big = np.max(np.abs(V[cells[:, 0], cells[:, 1]]))
    np.testing.assert_allclose(float(rounding), np.finfo(float).eps * (len(cells) - 1) * big)


def test_soft_values_goal_is_checked_as_a_cell():
    # (2.7, 1) was truncated to (2, 1) and "21" read as (2, 1), silently; (2, 1, 0) raised a
    # bare IndexError ("too many indices for array") from the passable mask
    pas = np.ones((3, 4), bool)
    pas[0, 3] = False
    mdp = rj.GridMDP(np.ones((3, 4, 1)), pas)
    kw = dict(beta=0.5, step_cost=3.0)
    v = rj.soft_values(mdp, (2, 1), [0.0], **kw).values
    assert float(v[2, 1]) == 0.0
    for bad in [(2.7, 1), "21", (2, 1, 0), (True, 1)]:
        with pytest.raises(ValueError, match=r"goal must be a \(row, col\) pair of integers"):
            rj.soft_values(mdp, bad, [0.0], **kw)
    with pytest.raises(ValueError, match=r"goal \(3, 0\) is off the 3x4 map"):
        rj.soft_values(mdp, (3, 0), [0.0], **kw)
    with pytest.raises(ValueError, match=r"goal \(0, 3\) is impassable"):
        rj.soft_values(mdp, (0, 3), [0.0], **kw)
