"""The solver on long paths (§2 "Convergence"): a serpentine maze, long corridors,
a 3-wide corridor and a random map with obstacles and a long demonstration, against the direct
sparse solve of ``tests/reference.py`` (float64; no value iteration in the reference).

float64 must match to 1e-9 relative (log-likelihood, values, expected visitation); float32
must match to 1e-4 or warn that float32 cannot hold the digits (naming precision).

Each map shape compiles three programs per dtype and solver (4-7 s each, to run for
milliseconds), so the default run shares shapes: the maze and the random map are both
41x41x3 (only the likelihood, which depends on the demonstration's length, compiles again),
float32 is checked on the 1x500 corridor (both solvers) and the 1x2000 one, and the variants
whose solver, dtype and transposition are covered there run with ``-m slow``."""

import warnings

import jax.numpy as jnp
import numpy as np
import pytest
import reference as ref

import rabrl_jax as rj
from rabrl_jax.engine.mdp import SolverOptions


def _corridor(n, width=1):
    pas = np.ones((width, n), bool)
    cells = np.array([(width // 2, j) for j in range(n)])
    return pas, cells


MAZE = 41
"""Side of the serpentine maze and of the random map (one shape for both: see the module
docstring)."""

D = 3
"""Features of the maze (all zero) and of the random map."""

SLOW = pytest.mark.slow


def _random_long(seed=3, H=MAZE, W=MAZE, D=D):
    """A random map with obstacles and a long demonstration (a random walk of 80 cells)."""
    phi, pas, rng = ref.random_map(seed, H, W, D, obstacle_frac=0.2)
    cells = ref.random_walk_demo(pas, rng, 80)
    w = np.array([-1.0, 0.0, 0.5])
    return phi, pas, cells, w


def _run(phi, pas, cells, w, c, dtype, beta=1.0, options=None):
    """Engine results and every warning they raised."""
    mdp = rj.GridMDP(phi, pas, dtype=dtype)
    demo = rj.Demonstration(cells)
    kw = dict(beta=beta, step_cost=c, options=options)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = rj.soft_values(mdp, tuple(cells[-1]), w, **kw)
        ll = float(rj.log_likelihood(mdp, demo, w, **kw))
        d = np.asarray(rj.state_visitation(mdp, demo, w, **kw), np.float64)
    return res, ll, d, [str(x.message) for x in caught]


def _reference(phi, pas, cells, w, c, beta=1.0):
    v, _ = ref.direct_values(phi, pas, w, beta, c, tuple(cells[-1]))
    ll = ref.direct_log_likelihood(phi, pas, w, beta, c, cells)
    d = ref.direct_visitation(phi, pas, w, beta, c, cells[0], tuple(cells[-1]))
    return v, ll, d


def _opts(method):
    return None if method is None else SolverOptions(method=method)


def _check64(phi, pas, cells, w, c, beta=1.0, method=None):
    res, ll, d, msgs = _run(phi, pas, cells, w, c, jnp.float64, beta, _opts(method))
    v_ref, ll_ref, d_ref = _reference(phi, pas, cells, w, c, beta)
    assert not msgs, msgs
    assert bool(res.converged)
    v = np.asarray(res.values, np.float64)
    np.testing.assert_array_equal(np.isfinite(v), np.isfinite(v_ref))
    fin = np.isfinite(v_ref)
    np.testing.assert_allclose(v[fin], v_ref[fin], rtol=1e-9)
    np.testing.assert_allclose(ll, ll_ref, rtol=1e-9)
    np.testing.assert_allclose(d, d_ref, rtol=1e-9, atol=1e-9 * d_ref.max())
    np.testing.assert_allclose(
        np.einsum("hw,hwd->d", d, phi), np.einsum("hw,hwd->d", d_ref, phi), rtol=1e-9, atol=1e-9
    )


def _check32(phi, pas, cells, w, c, beta=1.0, method=None):
    """float32: within 1e-4 of the reference, or a warning that names precision."""
    res, ll, d, msgs = _run(phi, pas, cells, w, c, jnp.float32, beta, _opts(method))
    _, ll_ref, d_ref = _reference(phi, pas, cells, w, c, beta)
    if any("precision" in m and "float64" in m for m in msgs):
        return "warned"
    assert not msgs, msgs
    np.testing.assert_allclose(ll, ll_ref, rtol=1e-4)
    np.testing.assert_allclose(d.sum(), d_ref.sum(), rtol=1e-4)
    return "accurate"


# ---------------------------------------------------------------------------------------------
# long paths where a per-sweep change stopping rule or a fixed cap would stop early


SOLVERS = ["jacobi", "line"]
"""The two linear-domain solvers ``method="auto"`` chooses between; each must be exact alone."""


@pytest.mark.parametrize(
    "method",
    [pytest.param("jacobi", marks=SLOW), "line"],  # jacobi: exact on the random map
)
def test_serpentine_maze_float64_is_exact(method):
    """41x41 serpentine (802-step demonstration): a fixed cap ``10 (H + W) + 500`` would stop
    the iteration early (log-likelihood 1e-3 off); the map-derived cap does not."""
    pas, cells = ref.serpentine(MAZE, MAZE)
    _check64(np.zeros((MAZE, MAZE, D)), pas, cells, np.zeros(D), 3.0, method=method)


def test_auto_picks_the_line_solver_for_mazes_and_corridors_only():
    assert rj.GridMDP(np.zeros((41, 41, 1)), ref.serpentine(41, 41)[0]).static().method == "line"
    assert rj.GridMDP(np.zeros((1, 500, 1))).static().method == "line"
    assert rj.GridMDP(np.zeros((500, 1, 1))).static().method == "line"
    assert rj.GridMDP(np.zeros((64, 64, 1))).static().method == "jacobi"
    assert rj.GridMDP(np.zeros((64, 64, 1)), slip=0.1).static().method == "auto"  # log space
    assert rj.GridMDP(np.zeros((1, 500, 1))).longest_path == 499


@pytest.mark.parametrize(
    "method",
    [pytest.param("jacobi", marks=SLOW), "line"],  # jacobi float32: the random map
)
def test_long_corridor_float32_is_accurate_or_warns(method):
    """1x500 corridor, step cost 3.5: a per-sweep change test would declare convergence after
    one block (the change e^{-2c} is below tol |V|) with the log-likelihood 2.5 % off."""
    pas, cells = _corridor(500)
    _check32(np.zeros((1, 500, 1)), pas, cells, np.zeros(1), 3.5, method=method)


def test_long_corridor_float32_values_are_not_falsely_converged():
    """soft_values must not report convergence with V(start) off by far more than tol |V|."""
    pas, cells = _corridor(500)
    mdp = rj.GridMDP(np.zeros((1, 500, 1)), pas, dtype=jnp.float32)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = rj.soft_values(mdp, (0, 499), [0.0], beta=1.0, step_cost=3.5)
    v_ref, _ = ref.direct_values(np.zeros((1, 500, 1)), pas, [0.0], 1.0, 3.5, (0, 499))
    err = abs(float(res.values[0, 0]) - v_ref[0, 0]) / abs(v_ref[0, 0])
    named = any("precision" in str(x.message) for x in caught)
    assert named or (bool(res.converged) and err < 1e-5), (err, bool(res.converged))


# ---------------------------------------------------------------------------------------------
# more long paths, both dtypes


@SLOW  # float64 on long paths with each solver: the maze and the random map
@pytest.mark.parametrize("method", SOLVERS)
@pytest.mark.parametrize("n", [300, 1000])
def test_corridor_float64(n, method):
    pas, cells = _corridor(n)
    _check64(np.zeros((1, n, 1)), pas, cells, np.zeros(1), 3.5, method=method)


THREE_WIDE = [
    pytest.param("jacobi", False, marks=SLOW),  # Jacobi and the line solver on wide maps:
    pytest.param("line", False, marks=SLOW),  # the maze, the random map, the 1x500 corridor
    ("line", True),  # the only tall map in the default run: the line solver transposes it
    pytest.param("jacobi", True, marks=SLOW),  # Jacobi does not transpose
]


def _three_wide(tall):
    pas, cells = _corridor(250, width=3)
    phi = np.zeros((3, 250, 1))
    if tall:  # the line solver works on the transposed map
        pas, phi, cells = pas.T, phi.transpose(1, 0, 2), cells[:, ::-1]
    return phi, pas, cells


@pytest.mark.parametrize("method,tall", THREE_WIDE)
def test_three_wide_corridor_float64(method, tall):
    phi, pas, cells = _three_wide(tall)
    _check64(phi, pas, cells, np.zeros(1), 3.0, method=method)


@SLOW  # float32 on long corridors with each solver: test_long_corridor_float32_is_accurate_...
@pytest.mark.parametrize("method,tall", [("jacobi", False), ("line", False), ("line", True)])
def test_three_wide_corridor_float32(method, tall):
    phi, pas, cells = _three_wide(tall)
    _check32(phi, pas, cells, np.zeros(1), 3.0, method=method)


@pytest.mark.parametrize("method", SOLVERS)
def test_random_map_with_obstacles_and_a_long_demonstration(method):
    phi, pas, cells, w = _random_long()
    _check64(phi, pas, cells, w, 3.0, beta=0.8, method=method)


@SLOW  # float32 with each solver: test_long_corridor_float32_is_accurate_or_warns
@pytest.mark.parametrize("method", SOLVERS)
def test_random_map_with_obstacles_and_a_long_demonstration_float32(method):
    phi, pas, cells, w = _random_long()
    _check32(phi, pas, cells, w, 3.0, beta=0.8, method=method)


@pytest.mark.slow
def test_serpentine_maze_float32_is_accurate_or_warns():
    pas, cells = ref.serpentine(21, 21)
    assert _check32(np.zeros((21, 21, 1)), pas, cells, np.zeros(1), 3.0) in ("warned", "accurate")


def test_long_corridor_float32_names_precision():
    """1x2000 in float32: |V| ~ 7000 over 2000 steps leaves no digits for the log-likelihood."""
    pas, cells = _corridor(2000)
    mdp = rj.GridMDP(np.zeros((1, 2000, 1)), pas, dtype=jnp.float32)
    with pytest.warns(RuntimeWarning, match="precision.*float64"):
        rj.log_likelihood(mdp, rj.Demonstration(cells), [0.0], beta=1.0, step_cost=3.5)


# ---------------------------------------------------------------------------------------------
# honest reporting


def test_cap_is_reported_by_the_likelihood():
    pas, cells = ref.serpentine(11, 11)
    mdp = rj.GridMDP(np.zeros((11, 11, 1)), pas, dtype=jnp.float64)
    opts = SolverOptions(max_iters=30)
    with pytest.warns(RuntimeWarning, match="did not converge.*max_iters"):
        rj.log_likelihood(
            mdp, rj.Demonstration(cells), [0.0], beta=1.0, step_cost=3.0, options=opts
        )
    with pytest.warns(RuntimeWarning, match="soft_values: .*did not converge"):
        res = rj.soft_values(mdp, (10, 10), [0.0], beta=1.0, step_cost=3.0, options=opts)
    assert not bool(res.converged)
    assert int(res.num_iters) <= 30 + 16
