"""Warm starts (§11.4): a solve started from the values of a nearby reward reaches the same
fixed point as a cold one, in no more sweeps; MCMC with warm starts samples the same density."""

import functools
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference as ref

import rabrl_jax as rj
from rabrl_jax.engine import mdp as M
from rabrl_jax.engine.mcmc import GaussianPrior


def _problem(seed=2, H=12, W=14, D=3, length=30):
    phi, pas, rng = ref.random_map(seed, H, W, D)
    cells = ref.random_walk_demo(pas, rng, length)
    return phi, pas, cells


def _solve(mdp, theta, goal, st, init=None):
    """One solve under ``jit`` (as the library runs its kernels): one program per solver and
    start (cold or warm), instead of one per operation."""
    return _solve_jit(mdp.dynamics, jnp.asarray(theta, mdp.dtype), jnp.asarray([goal]), st, init)


@functools.partial(jax.jit, static_argnums=(3,))
def _solve_jit(dyn, theta, goal, st, init):
    r = M.reward_map(dyn.features, theta, 3.0)
    gm = M.goal_masks(goal, r.shape)[0]
    return M.soft_value_iteration(r, gm, dyn, st, init)


@pytest.mark.parametrize(
    ("method", "slip"),
    [
        ("jacobi", 0.0),
        ("line", 0.0),
        # the log-space solver in the default run: "auto" with slip runs it (solver.entry_for)
        pytest.param("log", 0.0, marks=pytest.mark.slow),
        ("auto", 0.2),
    ],
)
def test_warm_start_reaches_the_cold_fixed_point_in_fewer_sweeps(method, slip):
    phi, pas, cells = _problem()
    goal = tuple(cells[-1])
    mdp = rj.GridMDP(phi, pas, slip=slip, dtype=jnp.float64)
    st = mdp.static(rj.SolverOptions(method=method))
    theta0, theta1 = np.array([-0.5, 0.2, 0.0]), np.array([-0.5, 0.2, 0.001])
    prev = _solve(mdp, theta0, goal, st)
    cold = _solve(mdp, theta1, goal, st)
    warm = _solve(mdp, theta1, goal, st, prev.values)
    assert bool(cold.converged) and bool(warm.converged)
    fin = np.asarray(cold.values) > M.REACH
    np.testing.assert_array_equal(fin, np.asarray(warm.values) > M.REACH)
    np.testing.assert_allclose(
        np.asarray(warm.values)[fin], np.asarray(cold.values)[fin], rtol=1e-10
    )
    assert int(warm.num_iters) < int(cold.num_iters), (method, slip)
    # a warm start from the exact fixed point converges at once
    again = _solve(mdp, theta1, goal, st, cold.values)
    assert int(again.num_iters) <= max(M.SCALED_BLOCK, M.LOG_BLOCK) * 2


def test_warm_likelihood_and_gradient_equal_cold():
    phi, pas, cells = _problem(3)
    mdp = rj.GridMDP(phi, pas, dtype=jnp.float64)
    arrays = M.demo_arrays(mdp, [cells, cells[3:]])
    st = mdp.static()
    dyn = mdp.dynamics

    def ll(theta, init):
        r = M.reward_map(dyn.features, theta, 3.0)
        out, values = M.demo_log_likelihood_warm(r, arrays, dyn, st, init)
        return jnp.sum(out), values

    grad = jax.jit(jax.value_and_grad(ll, has_aux=True))  # one program per start (cold, warm)
    th0 = jnp.asarray([-0.4, 0.1, 0.3])
    (_, v0), _ = grad(th0, None)  # the cold program again
    th1 = th0 + 0.002
    (cold, _), g_cold = grad(th1, None)
    (warm, _), g_warm = grad(th1, v0)
    np.testing.assert_allclose(float(warm), float(cold), rtol=1e-11)
    np.testing.assert_allclose(np.asarray(g_warm), np.asarray(g_cold), rtol=1e-9)
    plain = jax.jit(
        lambda th: M.demo_log_likelihood(M.reward_map(dyn.features, th, 3.0), arrays, dyn, st)
    )(th1)
    np.testing.assert_allclose(float(jnp.sum(plain)), float(cold), rtol=1e-12)


@pytest.mark.slow  # the chains of tests/test_mcmc_warm.py cover this in the default run
def test_mcmc_with_warm_starts_samples_the_same_density():
    """The log-density recorded with warm-started solves equals a cold evaluation."""
    mdp = rj.GridMDP(
        np.eye(2)[np.array([[0, 0, 1, 1], [0, 1, 1, 0], [1, 1, 0, 0]])], dtype=jnp.float64
    )
    cells = [(0, 0), (1, 1), (2, 2), (2, 3)]
    kw = dict(
        beta=1.0,
        step_cost=5.0,
        num_chains=2,
        num_samples=15,
        num_warmup=15,
        key=jax.random.key(0),
        sampler="mala",
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # too few samples for ESS / R-hat
        res = rj.mcmc_posterior(mdp, [cells], warm_start=True, prior=GaussianPrior(0.0, 1.0), **kw)
    w = res.samples.reshape(-1, 2)
    assert np.all(np.isfinite(w))
    ll = np.asarray(rj.log_likelihood(mdp, [cells], w, beta=1.0, step_cost=5.0), np.float64)
    prior = -0.5 * np.sum(w**2, axis=1) - np.log(2 * np.pi)  # GaussianPrior(0, 1), D = 2
    np.testing.assert_allclose(res.log_density.reshape(-1), ll + prior, rtol=1e-8, atol=1e-8)
