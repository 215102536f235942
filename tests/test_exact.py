"""The exact-posterior pipeline (engine/exact.py): only the distinct likelihoods are solved
when features are absent from the map, with the same posterior as the full solve."""

import numpy as np
import pytest
import reference as ref
from scipy.special import logsumexp

import rabrl_jax as rj
from rabrl_jax.engine import exact, priors
from rabrl_jax.engine.devices import resolve_devices

VALUES = [-1.0, 0.0, 1.0]


def _map_with_absent_features(on_obstacles: bool):
    """The 6x6 two-terrain map of tests/test_posterior.py with two more features: feature 2
    nowhere, feature 3 nowhere or only on obstacles (never on a passable cell)."""
    phi2, pas, rng = ref.random_map(3, 6, 6, 2)
    demos = [ref.random_walk_demo(pas, rng, 5) for _ in range(2)]
    phi = np.concatenate([phi2, np.zeros((6, 6, 2))], axis=-1)
    if on_obstacles:
        phi[~pas, 3] = 1.0
    return rj.GridMDP(phi, pas, dtype=np.float64), demos


def _full_solve(mdp, demos, space, beta, c, log_prior):
    """Every one of the |W|^D vectors solved, then (3.3) by hand: the plain computation."""
    arrays = rj.engine.mdp.demo_arrays(mdp, demos)
    thetas = beta * space.weights
    batch = exact.solve_batch(
        mdp, arrays, thetas, c, mdp.static(), chunk=space.size, devices=resolve_devices(1)
    )
    joint = batch.ll.sum(1) + log_prior
    return joint - logsumexp(joint), batch.ll


@pytest.mark.parametrize("on_obstacles", [False, True])
def test_reduced_solve_equals_the_full_solve(on_obstacles, monkeypatch):
    mdp, demos = _map_with_absent_features(on_obstacles)
    space = rj.RewardSpace(VALUES, 4)
    prior = priors.dirichlet([1.5, 4.0, 1.5, 2.0])  # does not factorise over features
    solved = []
    real = exact.solve_batch

    def counting(mdp, arrays, thetas, *a, **kw):
        solved.append(thetas.shape[0])
        return real(mdp, arrays, thetas, *a, **kw)

    monkeypatch.setattr(exact, "solve_batch", counting)
    post = rj.discrete_posterior(mdp, demos, space, beta=0.5, prior=prior, step_cost=3.0)
    assert solved == [3**2]  # the two seen features only, not 3**4
    monkeypatch.setattr(exact, "solve_batch", real)
    lp, ll = _full_solve(mdp, demos, space, 0.5, 3.0, prior.log_prob(space))
    np.testing.assert_array_equal(post.demo_log_likelihood, ll)
    np.testing.assert_allclose(post.log_prob, lp, rtol=1e-13, atol=1e-13)
    assert post.diagnostics.impossible.shape == (2,) or post.diagnostics.impossible.size == 2


def test_the_estimate_and_the_guard_count_the_reduced_space():
    mdp, demos = _map_with_absent_features(False)
    space = rj.RewardSpace(VALUES, 4)
    est = rj.estimate_sweep(mdp, demos, space, betas=[0.3, 1.0])
    assert (est.space_size, est.solved_size, est.num_rows) == (81, 9, 18)
    assert "(9 distinct likelihoods)" in est.summary()
    # a space of 3^30 vectors whose 28 unseen features leave 9 solves: refused only for the
    # host memory of its results, never for the time of its solves
    big = rj.RewardSpace(VALUES, 30)
    phi = np.concatenate([mdp.features_np, np.zeros((6, 6, 26))], axis=-1)
    wide = rj.GridMDP(phi, mdp.passable_np)
    e = rj.estimate_sweep(wide, demos, big, betas=[0.3], max_seconds=1e-3)
    assert e.num_rows == 9 and e.space_size == 3**30
    with pytest.raises(ValueError, match="host memory"):
        rj.discrete_posterior(wide, demos, big, beta=0.3, max_seconds=1e-3)


def test_reduction_rows_by_hand():
    space = rj.RewardSpace(VALUES, 3)
    mdp = rj.GridMDP(np.stack([np.ones((2, 2)), np.zeros((2, 2)), np.eye(2)], axis=-1))
    red = exact.reduction(mdp, space)
    np.testing.assert_array_equal(red.seen, [0, 2])
    assert red.reduced and red.space.size == 9
    rows = red.rows_of(np.arange(space.size))
    # each full vector's row holds the same values on the seen features
    np.testing.assert_array_equal(red.space.weights[rows], space.weights[:, [0, 2]])
    w = red.weights()
    assert w.shape == (9, 3) and np.all(w[:, 1] == 0)
    full = exact.reduction(rj.GridMDP(np.ones((2, 2, 3))), space)
    assert not full.reduced
    np.testing.assert_array_equal(full.rows_of([5, 7]), [5, 7])
