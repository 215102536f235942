"""The maximum-entropy IRL baseline (§6)."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from compiles import count_compiles

import rabrl_jax as rj
from rabrl_jax.engine.baseline import maxent_irl


@pytest.fixture(scope="module")
def road():
    """Grass with an asphalt road along row 3; no mud anywhere (feature 2 never seen)."""
    lab = np.zeros((7, 10), int)
    lab[3] = 1
    mdp = rj.GridMDP(np.eye(3)[lab], None, 8, dtype=jnp.float64)
    demos = [
        rj.Demonstration([(3, c) for c in range(0, 10)]),
        rj.Demonstration([(3, c) for c in range(8, 0, -1)]),
    ]
    c = rj.default_step_cost(mdp, [-2, -1, 0, 1], 0.3)
    return mdp, demos, c


def test_unseen_feature_keeps_initial_weight(road):
    mdp, demos, c = road
    init = np.array([0.0, 0.0, 0.37])
    w = maxent_irl(mdp, demos, beta=0.3, step_cost=c, num_steps=40, init=init)
    assert w.shape == (3,) and w.dtype == np.float64
    assert w[2] == 0.37  # zero gradient: exactly unchanged
    assert w[1] > w[0]  # asphalt above grass
    ll0 = float(rj.log_likelihood(mdp, demos, init, beta=0.3, step_cost=c))
    ll1 = float(rj.log_likelihood(mdp, demos, w, beta=0.3, step_cost=c))
    assert ll1 > ll0


def test_bounds_and_custom_optimizer(road):
    mdp, demos, c = road
    w = maxent_irl(
        mdp,
        demos,
        beta=0.3,
        step_cost=c,
        optimizer=optax.sgd(0.5),
        num_steps=30,
        bounds=(-2.0, 1.0),
    )
    assert np.all(w >= -2.0) and np.all(w <= 1.0)
    assert w[2] == 0.0 and w[1] > w[0]


def test_zero_steps_and_errors(road):
    mdp, demos, c = road
    np.testing.assert_array_equal(maxent_irl(mdp, demos, beta=0.3, step_cost=c, num_steps=0), 0)
    with pytest.raises(ValueError, match="num_steps"):
        maxent_irl(mdp, demos, beta=0.3, step_cost=c, num_steps=-1)
    with pytest.raises(ValueError, match="init must have shape"):
        maxent_irl(mdp, demos, beta=0.3, step_cost=c, init=[0.0, 1.0])
    with pytest.raises(ValueError, match="step_cost"):
        maxent_irl(mdp, demos, beta=0.3, step_cost=None)
    with pytest.raises(ValueError, match="bounds"):
        maxent_irl(mdp, demos, beta=0.3, step_cost=c, bounds=(1.0, -1.0))
    with pytest.raises(ValueError, match="demonstration 0"):
        maxent_irl(mdp, [rj.Demonstration([(3, 0), (3, 12)])], beta=0.3, step_cost=c)
    # a step cost below the convergence bound walked the weights to the edge of convergence
    # ([-6.93, -6.92, 0] for step_cost 0.1, no warning): refused before the ascent
    log_a = np.log(mdp.num_actions)
    with pytest.raises(ValueError, match="at the initial weights"):
        maxent_irl(mdp, demos, beta=0.3, step_cost=0.1)
    with pytest.raises(ValueError, match="at or below the convergence bound"):
        maxent_irl(mdp, demos, beta=0.3, step_cost=log_a + 0.1, init=[1.0, 1.0, 1.0])
    maxent_irl(mdp, demos, beta=0.3, step_cost=log_a + 0.1, bounds=(-2.0, 0.0), num_steps=1)


def test_default_ascent_stops_at_its_fixed_point_with_the_same_weights(road, monkeypatch):
    """On a box, projected Adam reaches a fixed point (asphalt at the top, grass at the
    bottom, the unseen feature at 0): with the default optimizer maxent_irl stops there, with
    the weights of the same Adam given explicitly, which runs every step."""
    from rabrl_jax.engine import baseline

    mdp, demos, c = road
    kw = dict(beta=0.3, step_cost=c, num_steps=60, bounds=(-2.0, 1.0))
    calls, check = [], baseline._at_fixed_point

    def spy(*args):
        calls.append(check(*args))
        return calls[-1]

    monkeypatch.setattr(baseline, "_at_fixed_point", spy)
    full = maxent_irl(mdp, demos, optimizer=optax.adam(baseline.DEFAULT_LEARNING_RATE), **kw)
    assert calls == []  # a given optimizer runs every step
    np.testing.assert_array_equal(full, [-2.0, 1.0, 0.0])
    got = maxent_irl(mdp, demos, **kw)
    np.testing.assert_array_equal(got, full)
    assert calls[-1] and not any(calls[:-1]) and len(calls) < 60


def test_step_diagnostics_are_those_of_a_plain_solve(road):
    """The ascent's step returns its solves' diagnostics with the gradient: the same
    log-likelihood, convergence and rounding as a plain (non-differentiated) solve, and the
    gradient of central finite differences of that plain log-likelihood."""
    from rabrl_jax.engine import mdp as M

    mdp, demos, c = road
    arrays = M.pad_demo_arrays(M.demo_arrays(mdp, demos))
    st, dyn = mdp.solve_spec(mdp.static()), mdp.solve_dynamics

    def with_checks(th):
        res = M.demo_log_likelihood_result(M.reward_map(dyn.features, th, c), arrays, dyn, st)
        return jnp.sum(res.log_likelihood), res

    def plain(th):
        r = M.reward_map(dyn.features, th, c)
        return M.demo_log_likelihood_plain(r, arrays, dyn, st)

    th = np.array([-0.3, 0.2, 0.1])
    (total, res), grad = jax.jit(jax.value_and_grad(with_checks, has_aux=True))(th)
    # one program for the plain solve at th and at the six finite-difference points
    h, eye = 1e-5, np.eye(3)
    points = jnp.asarray(np.concatenate([th[None], th + h * eye, th - h * eye]))
    ref = jax.jit(jax.vmap(plain))(points)
    totals = np.asarray(ref.log_likelihood).sum(axis=1)
    np.testing.assert_allclose(np.asarray(res.log_likelihood), np.asarray(ref.log_likelihood[0]))
    np.testing.assert_array_equal(np.asarray(res.converged), np.asarray(ref.converged[0]))
    np.testing.assert_allclose(np.asarray(res.rounding), np.asarray(ref.rounding[0]), rtol=1e-6)
    fd = (totals[1:4] - totals[4:7]) / (2 * h)
    np.testing.assert_allclose(np.asarray(grad), fd, rtol=1e-6, atol=1e-8)
    assert float(total) == pytest.approx(float(totals[0]), rel=1e-12)


def test_final_weights_are_checked_like_check_solves():
    """float32 on a long corridor: the solves at the final weights cannot hold the digits, and
    maxent_irl says so (from its own step's solves) as check_solves does."""
    from rabrl_jax.engine.mdp import check_solves

    mdp = rj.GridMDP(np.zeros((1, 400, 1)), dtype=jnp.float32)
    demo = rj.Demonstration([(0, i) for i in range(400)])
    with pytest.warns(RuntimeWarning, match=r"maxent_irl \(final weights\).*use float64"):
        w = maxent_irl(mdp, demo, beta=1.0, step_cost=3.5, num_steps=1)
    with pytest.warns(RuntimeWarning, match="use float64"):
        assert check_solves(mdp, demo, w, beta=1.0, step_cost=3.5) == (True, False)


def test_a_second_ascent_compiles_nothing(road):
    """The step is one program per map bucket, demonstration pack and optimizer: another beta,
    step cost, box (or none), initial weights or demonstration of another length in the same
    bucket compile nothing."""
    mdp, demos, c = road
    maxent_irl(mdp, demos, beta=0.3, step_cost=c, num_steps=3, bounds=(-2.0, 1.0))
    other = [rj.Demonstration([(2, 0)] + [(3, col) for col in range(10)]), demos[1]]
    with count_compiles() as n:
        w = maxent_irl(mdp, other, beta=0.7, step_cost=c + 0.5, num_steps=3, bounds=(-1.5, 2.0))
        maxent_irl(mdp, demos, beta=0.3, step_cost=c, num_steps=2, init=[0.1, 0.2, 0.3])
    assert n[0] == 0
    assert w[1] > w[0] and np.all(w >= -1.5) and np.all(w <= 2.0)


class _NoHash:
    """An optimizer object that cannot be hashed (it defines ``__eq__`` only)."""

    def __init__(self, opt):
        self.init, self.update = opt.init, opt.update

    def __eq__(self, other):
        return self is other

    __hash__ = None


def test_an_unhashable_optimizer_runs_as_a_hashable_one(road):
    mdp, demos, c = road
    kw = dict(beta=0.3, step_cost=c, num_steps=5)
    want = maxent_irl(mdp, demos, optimizer=optax.sgd(0.5), **kw)
    got = maxent_irl(mdp, demos, optimizer=_NoHash(optax.sgd(0.5)), **kw)
    np.testing.assert_array_equal(got, want)
