"""The batched solve's (vector, goal) pairs in lanes of fixed width (rabrl_jax.engine.mdp.pairs):
the same numbers as every (vector, goal) in one ``vmap``, in any width and goal count up to the
slots, and one program for every goal count."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from compiles import count_compiles

import rabrl_jax as rj
from rabrl_jax.engine import mdp as M
from rabrl_jax.engine.mdp import pairs


def _problem(goals: int):
    rng = np.random.default_rng(3)
    phi = np.eye(3)[rng.integers(0, 3, (13, 10))]
    pas = rng.random((13, 10)) > 0.15
    ends = [(9, 9), (0, 9), (12, 0), (6, 5)][:goals]
    demos = []
    for k, end in enumerate(ends):
        start = (k % 3, 0)
        cells = [start]
        while cells[-1] != end:  # a straight-ish path: rows first, then columns
            r, c = cells[-1]
            r += (end[0] > r) - (end[0] < r)
            if r == end[0] or k % 2:
                c += (end[1] > c) - (end[1] < c)
            cells.append((r, c))
        demos.append(rj.Demonstration(np.array(cells)))
    for d in demos:
        pas[tuple(np.asarray(d.cells).T)] = True
    return rj.GridMDP(phi, pas, dtype=jnp.float64), demos


SLOW = pytest.mark.slow

WIDTHS = [
    (1, 7),  # one goal in lanes wider than its pairs: 9 pairs in 2 lanes, 5 padding pairs
    (3, 4),  # several goals in lanes that do not divide the pairs: 27 in 7 lanes, 1 padding
    pytest.param(1, 1, marks=SLOW),  # each width compiles a program of its own (1.3-1.7
    pytest.param(1, 4, marks=SLOW),  # CPU-s), another goal count on it 0.6-0.8 CPU-s: the
    pytest.param(3, 1, marks=SLOW),  # default run checks two widths and both goal counts,
    pytest.param(3, 7, marks=SLOW),  # the rest (width 1: one pair a lane) with -m slow
]
"""(goals, width) cases of :func:`test_pairs_equal_one_vmap_to_the_last_bit`."""


@pytest.mark.parametrize(("goals", "width"), WIDTHS)
def test_pairs_equal_one_vmap_to_the_last_bit(goals, width):
    """Every field against :func:`batch_log_likelihood` (every (vector, goal) in one vmap, on
    the goal bucket's slots) for the solved vectors; slots past the goal count are not solved
    (NEG values, converged, 0 sweeps); the rows of padding vectors are to be cropped."""
    mdp, demos = _problem(goals)
    st, dyn = mdp.static(), mdp.solve_dynamics
    host = M.demo_arrays(mdp, demos, on_device=False)
    slots = M.pad_demo_arrays(host, pairs.goal_slots)
    plain = M.pad_demo_arrays(host)
    assert slots.goals.shape[0] == 8 and plain.goals.shape[0] == M.bucket(goals)
    rng = np.random.default_rng(goals + width)
    thetas = jnp.asarray(rng.normal(0.0, 0.4, (10, 3)))
    c = jnp.asarray(0.3, jnp.float64)
    real = 9  # the tenth vector is padding: none of its pairs is solved
    count = -(-real * goals // width)
    got = jax.jit(pairs.pair_log_likelihood, static_argnums=(4, 7))(
        thetas, c, count, goals, width, slots, dyn, st,
        mdp.goal_reach_on_device(np.asarray(slots.goals)),
    )  # fmt: skip
    reach = mdp.goal_reach_on_device(np.asarray(plain.goals))

    @jax.jit
    def one_vmap(thetas, c, arrays, dyn, reach):
        rewards = jax.vmap(lambda t: M.reward_map(dyn.features, t, c))(thetas)
        return M.batch_log_likelihood(rewards, arrays, dyn, st, reach=reach)

    want = one_vmap(thetas, c, plain, dyn, reach)
    m = len(demos)
    for name in ("log_likelihood", "rounding"):
        a, b = np.asarray(getattr(got, name)), np.asarray(getattr(want, name))
        np.testing.assert_array_equal(a[:real, :m], b[:real, :m], err_msg=name)
    for name in ("converged", "num_iters", "values", "error"):
        a, b = np.asarray(getattr(got, name)), np.asarray(getattr(want, name))
        np.testing.assert_array_equal(a[:real, :goals], b[:real, :goals], err_msg=name)
    assert np.asarray(got.converged)[:, goals:].all()
    assert not np.asarray(got.num_iters)[:, goals:].any()
    assert (np.asarray(got.values)[:, goals:] == M.NEG).all()


def test_goal_slots():
    assert [pairs.goal_slots(g) for g in (1, 2, 3, 8, 9, 17)] == [8, 8, 8, 8, 16, 32]


def test_a_new_goal_count_compiles_nothing():
    """A posterior with 1, then 2, 3 and 4 goals (one more demonstration to a new goal each
    time): only the first compiles; each equals the posterior computed in one vmap
    (``sub_batch=0`` of the batched solve, every goal slot solved)."""

    mdp, demos = _problem(4)
    space = rj.RewardSpace([-1.0, 0.0, 1.0], 3)
    counts = _compiles_against_one_vmap(mdp, [demos[:k] for k in range(1, 5)], space)
    assert counts[1:] == [0, 0, 0], counts


def _compiles_against_one_vmap(mdp, demo_sets, space) -> list[int]:
    """The compilations of a posterior on each demonstration set in turn, each checked equal
    to the batched solve in one vmap (``sub_batch=0``) to the last bit."""
    from rabrl_jax.engine import exact

    counts = []
    for demos in demo_sets:
        with count_compiles() as n:
            post = rj.discrete_posterior(mdp, demos, space, beta=0.5, prior=rj.priors.uniform())
        counts.append(n[0])
        p = exact.prepare(
            mdp, demos, space, beta=0.5, prior=None, step_cost=None, options=None,
            settings=rj.ExecutionSettings(devices=1), what="reward space",
        )  # fmt: skip
        n_rows = p.estimate.num_rows
        batch = exact.solve_batch(
            p.mdp, p.arrays, p.thetas(0, n_rows), p.step_cost, p.st,
            chunk=p.estimate.chunk, devices=p.devices, sub_batch=0,
        )  # fmt: skip
        np.testing.assert_array_equal(post.log_likelihood, batch.ll.sum(-1))
    return counts


def test_goals_beyond_the_slots_run_in_groups():
    """More goals than the slots' floor run in groups of 8 goals on the same program: after
    a posterior with 8 goals, 9 and 12 goals compile nothing; each equals the posterior
    computed in one vmap (``sub_batch=0``, the goal bucket's slots) to the last bit, and
    the groups split the demonstrations by goal."""
    rng = np.random.default_rng(5)
    mdp = rj.GridMDP(np.eye(3)[rng.integers(0, 3, (14, 15))], dtype=jnp.float64)
    # 12 distinct goals: demonstration k runs along row k from the left edge
    demos = [rj.Demonstration(np.array([(k, c) for c in range(15 - k % 5)])) for k in range(12)]
    demos.append(demos[9])  # a second demonstration to the 10th goal: groups of 8 and 5
    groups = pairs.goal_groups(M.demo_arrays(mdp, demos, on_device=False))
    assert [len(g[0]) for g in groups] == [8, 4] and [len(g[1]) for g in groups] == [8, 5]
    assert sorted(np.concatenate([g[1] for g in groups]).tolist()) == list(range(13))
    space = rj.RewardSpace([-1.0, 0.0, 1.0], 3)
    counts = _compiles_against_one_vmap(mdp, [demos[:8], demos[:9], demos], space)
    assert counts[1:] == [0, 0], counts  # the first may come from the persistent cache
