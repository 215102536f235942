"""Posterior.update: more demonstrations without solving again (§4), against the full refit
and the plain-loop reference of the demonstrator model."""

import jax.numpy as jnp
import numpy as np
import pytest
import reference as ref

import rabrl_jax as rj
from rabrl_jax.engine import exact, priors

VALUES = [-1.0, 0.0, 1.0]

SLOW = pytest.mark.slow


def _demo_to(pas, rng, goal, length=5):
    """A random walk of ``length`` cells ending at ``goal`` (a reversed walk from it)."""
    for _ in range(1000):
        path = [tuple(goal)]
        for _ in range(length - 1):
            av = ref.available(pas, path[-1][0], path[-1][1], ref.MOVES_8)
            path.append(av[rng.integers(len(av))][1])
        if path[0] not in path[1:]:
            return np.array(path[::-1])
    raise RuntimeError("no walk found")


@pytest.fixture(scope="module")
def world():
    """The 6 x 6, D = 2 map of test_posterior with three demonstrations: 0 and 1 towards
    two goals, 2 towards demonstration 0's goal from elsewhere; and 3 towards a third goal."""
    phi, pas, rng = ref.random_map(0, 6, 6, 2)
    d0 = ref.random_walk_demo(pas, rng, 5)
    d1 = ref.random_walk_demo(pas, rng, 5)
    d2 = _demo_to(pas, rng, d0[-1])
    d3 = ref.random_walk_demo(pas, rng, 5)
    assert len({tuple(d[-1]) for d in (d0, d1, d3)}) == 3
    assert tuple(d2[0]) != tuple(d0[0])
    return phi, pas, [d0, d1, d2, d3]


def _mdp(world, dtype):
    phi, pas, _ = world
    return rj.GridMDP(phi, pas, dtype=dtype)


def assert_same(a, b, atol):
    """``a`` equals ``b`` (arrays to ``atol``; beta, step cost, prior and diagnostics)."""
    np.testing.assert_array_equal(np.asarray(a.beta), np.asarray(b.beta))
    assert a.step_cost == b.step_cost
    np.testing.assert_allclose(a.log_prior, b.log_prior, atol=1e-12)
    for name in ("log_prob", "log_likelihood", "demo_log_likelihood"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, name
        np.testing.assert_array_equal(np.isfinite(x), np.isfinite(y))
        f = np.isfinite(x)
        np.testing.assert_allclose(x[f], y[f], rtol=0, atol=atol, err_msg=name)
    da, db = a.diagnostics, b.diagnostics
    np.testing.assert_array_equal(da.goals, db.goals)
    np.testing.assert_array_equal(da.nonconverged, db.nonconverged)
    np.testing.assert_array_equal(da.impossible, db.impossible)
    assert da.max_iters_used == db.max_iters_used


UPDATES = [([0, 1], [2]), ([0, 1], [3]), ([0], [2, 3, 1])]
"""Demonstrations fitted first and added by the update: towards a kept goal, towards a new goal,
both at once."""


# float32: the same soft values in both paths; the terms are gathered in another program. The
# default run checks float32 on the update that adds known and new goals at once ("both"); its
# one-sided cases run with -m slow
@pytest.mark.parametrize(
    "dtype,atol,first,more",
    [
        pytest.param(jnp.float64, 1e-9, *UPDATES[0], id="known goal-float64"),
        pytest.param(jnp.float64, 1e-9, *UPDATES[1], id="new goal-float64"),
        pytest.param(jnp.float64, 1e-9, *UPDATES[2], id="both-float64"),
        pytest.param(jnp.float32, 1e-6, *UPDATES[0], id="known goal-float32", marks=SLOW),
        pytest.param(jnp.float32, 1e-6, *UPDATES[1], id="new goal-float32", marks=SLOW),
        pytest.param(jnp.float32, 1e-6, *UPDATES[2], id="both-float32"),
    ],
)
def test_update_equals_refit(world, dtype, atol, first, more):
    demos = world[2]
    mdp = _mdp(world, dtype)
    space = rj.RewardSpace(VALUES, 2)
    kw = dict(beta=0.6, prior=priors.modified_uniform())
    post = rj.discrete_posterior(mdp, [demos[i] for i in first], space, keep_values=True, **kw)
    up = post.update(mdp, [demos[i] for i in more])
    full = rj.discrete_posterior(mdp, [demos[i] for i in first + more], space, **kw)
    assert_same(up, full, atol)
    assert set(up.solves.kept_goals) == {tuple(d[-1]) for d in (demos[i] for i in first + more)}


def test_update_matches_reference_loop(world):
    """The new demonstration's terms equal the float64 reference demonstrator's."""
    phi, pas, demos = world
    mdp = _mdp(world, jnp.float64)
    space = rj.RewardSpace(VALUES, 2)
    post = rj.discrete_posterior(mdp, demos[:2], space, beta=0.6, keep_values=True)
    up = post.update(mdp, demos[2])
    c = post.step_cost
    want = [ref.demo_log_likelihood(phi, pas, w, 0.6, c, demos[2]) for w in space.weights]
    np.testing.assert_allclose(up.demo_log_likelihood[:, 2], want, rtol=1e-9, atol=1e-9)


def test_known_goal_costs_no_solve(world, monkeypatch):
    mdp = _mdp(world, jnp.float64)
    space = rj.RewardSpace(VALUES, 2)
    demos = world[2]
    post = rj.discrete_posterior(mdp, demos[:2], space, beta=0.6, keep_values=True)

    def no_solve(*a, **k):
        raise AssertionError("solve_batch called for a kept goal")

    monkeypatch.setattr(exact, "solve_batch", no_solve)
    up = post.update(mdp, [demos[2]])
    assert up.demo_log_likelihood.shape == (space.size, 3)
    with pytest.raises(AssertionError, match="kept goal"):  # a new goal does solve
        post.update(mdp, [demos[3]])


def test_kept_goal_counts_share_a_program(world):
    """Updates with demonstrations towards 1, 2 and 3 kept goals: the terms' program is compiled
    once (one call per goal), and each update equals the refit."""
    from compiles import count_compiles

    demos = world[2]
    mdp = _mdp(world, jnp.float64)
    space = rj.RewardSpace(VALUES, 2)
    post = rj.discrete_posterior(mdp, [demos[i] for i in (0, 1, 3)], space, beta=0.6,
                                 keep_values=True)  # fmt: skip
    counts = []
    for more in ([2], [2, 1], [3, 2, 1]):
        with count_compiles() as n:
            up = post.update(mdp, [demos[i] for i in more])
        counts.append(n[0])
        full = rj.discrete_posterior(mdp, [demos[i] for i in [0, 1, 3] + more], space, beta=0.6)
        assert_same(up, full, 1e-9)
    assert counts[1:] == [0, 0], counts


def test_chained_updates_from_the_prior_and_unkept_values(world):
    """from_prior -> update -> update equals the fit of all; a fit without kept values solves
    its known goal again and gives the same."""
    demos = world[2]
    mdp = _mdp(world, jnp.float64)
    space = rj.RewardSpace(VALUES, 2)
    full = rj.discrete_posterior(mdp, demos, space, beta=0.6, step_cost=3.0)
    p0 = rj.Posterior.from_prior(space, beta=0.6, step_cost=3.0)
    chained = p0.update(mdp, demos[:1]).update(mdp, demos[1:3]).update(mdp, demos[3])
    assert_same(chained, full, 1e-9)
    bare = rj.discrete_posterior(mdp, demos[:2], space, beta=0.6, step_cost=3.0)
    assert bare.solves.kept_goals == ()
    up = bare.update(mdp, demos[2:])
    assert_same(up, full, 1e-9)
    assert up.solves.kept_goals == ()


def test_update_several_betas_and_a_reduced_space(world):
    """Several betas in one posterior; a feature absent from the map (solved on the reduced
    space, each full vector takes its row)."""
    phi, pas, demos = world
    phi3 = np.concatenate([phi, np.zeros(phi.shape[:2] + (1,))], axis=-1)
    mdp = rj.GridMDP(phi3, pas, dtype=jnp.float64)
    space = rj.RewardSpace(VALUES, 3)
    kw = dict(beta=np.array([0.3, 0.6]), prior=priors.uniform())
    post = rj.discrete_posterior(mdp, demos[:2], space, keep_values=True, **kw)
    up = post.update(mdp, demos[2:])
    full = rj.discrete_posterior(mdp, demos, space, **kw)
    assert_same(up, full, 1e-9)


def test_update_refuses_before_any_work(world, monkeypatch):
    phi, pas, demos = world
    mdp = _mdp(world, jnp.float64)
    space = rj.RewardSpace(VALUES, 2)
    post = rj.discrete_posterior(mdp, demos[:2], space, beta=0.6, keep_values=True)

    def no_work(*a, **k):
        raise AssertionError("work done before the checks")

    monkeypatch.setattr(exact, "solve_batch", no_work)
    monkeypatch.setattr(exact, "prepare", no_work)
    other = rj.GridMDP(phi[::-1].copy(), pas[::-1].copy(), dtype=jnp.float64)
    with pytest.raises(ValueError, match="map differs"):
        post.update(other, demos[3])
    with pytest.raises(ValueError, match="map differs"):  # same map, other dtype
        post.update(_mdp(world, jnp.float32), demos[3])
    three = rj.GridMDP(np.concatenate([phi, phi[..., :1]], -1), pas, dtype=jnp.float64)
    with pytest.raises(ValueError, match="2 features but the map has 3"):
        post.update(three, demos[3])
    with pytest.raises(ValueError, match="differ from the solver options"):
        post.update(mdp, demos[3], options=rj.SolverOptions(method="log"))
    with pytest.raises(ValueError, match="keep_values"):
        post.update(mdp, demos[3], keep_values="yes")
    with pytest.raises(TypeError, match="GridMDP"):
        post.update(phi, demos[3])
    import dataclasses

    bare = dataclasses.replace(post, solves=None)
    with pytest.raises(ValueError, match="does not record the solves"):
        bare.update(mdp, demos[3])
    monkeypatch.undo()
    with pytest.raises(ValueError, match="no demonstrations"):
        post.update(mdp, [])
