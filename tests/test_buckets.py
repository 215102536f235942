"""Shapes that do not follow the data (rabrl_jax.engine.mdp: grid.bucket, GridMDP.solve_dynamics,
likelihood.pad_demo_arrays): a map padded to its size bucket and demonstrations padded to
bucketed length/count/goals give the numbers of the unpadded solve, and calls inside a bucket
compile nothing new."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from compiles import count_compiles
from exactness import assert_same_numbers

import rabrl_jax as rj
from rabrl_jax.engine import mdp as M


def test_bucket_sizes():
    got = [M.bucket(n) for n in (1, 2, 3, 4, 5, 6, 7, 9, 13, 17, 20, 25, 33, 49, 64, 65, 100)]
    assert got == [1, 2, 3, 4, 6, 6, 8, 12, 16, 24, 24, 32, 48, 64, 64, 96, 128]
    for n in range(1, 300):
        b = M.bucket(n)
        assert n <= b <= max(4, 1.5 * n)
    assert [M.demo_count_bucket(m) for m in (1, 2, 4, 5, 9)] == [8, 8, 8, 8, 16]
    assert [M.demo_length_bucket(n) for n in (2, 13, 64, 65, 100)] == [64, 64, 64, 96, 128]


def test_sub_batch_follows_the_buckets():
    """Every map size of a bucket gets the same sub-batch of pairs (the calls' shape)."""
    from rabrl_jax.engine.budget import sub_batch_for

    def sub(H, W):
        mdp = rj.GridMDP(np.ones((H, W, 1)))
        return sub_batch_for(mdp, mdp.static())

    assert sub(30, 30) == sub(31, 31) == sub(25, 32) != sub(33, 33)
    assert [sub(n, n) for n in (16, 32, 48, 64)] == [17, 4, 2, 1]


def _map(H, W, seed=1):
    rng = np.random.default_rng(seed)
    phi = np.eye(3)[rng.integers(0, 3, (H, W))]
    pas = rng.random((H, W)) > 0.15
    n = min(H, W)
    diag = np.array([[i, i] for i in range(n)])
    anti = np.array([[H - 1 - i, i] for i in range(min(4, n))])
    pas[diag[:, 0], diag[:, 1]] = True
    pas[anti[:, 0], anti[:, 1]] = True
    return phi, pas, [rj.Demonstration(diag), rj.Demonstration(anti)]


CASES = [  # (H, W, method, slip): padded on both sides, one side, or already a bucket
    (13, 10, "jacobi", 0.0),
    pytest.param(5, 11, "line", 0.0, marks=pytest.mark.slow),  # ~50 CPU-s of small programs
    pytest.param(13, 10, "line", 0.0, marks=pytest.mark.slow),
    pytest.param(13, 10, "auto", 0.1, marks=pytest.mark.slow),
    pytest.param(12, 12, "jacobi", 0.0, marks=pytest.mark.slow),
]


@pytest.mark.parametrize(("H", "W", "method", "slip"), CASES)
def test_padded_solve_equals_the_unpadded_one(H, W, method, slip):
    """The kernels on the real map (no padding anywhere) against the padded path."""
    phi, pas, demos = _map(H, W)
    mdp = rj.GridMDP(phi, pas, dtype=jnp.float64, slip=slip)
    st = mdp.static(rj.SolverOptions(method=method))
    theta = jnp.asarray([-0.5, 0.25, 0.1])
    arrays = M.demo_arrays(mdp, demos)

    @jax.jit  # one program per shape (op by op, each small step compiles a program of its own)
    def solve(arr, dyn):
        r = M.reward_map(dyn.features, theta, 3.0)
        return M.demo_log_likelihood_plain(r, arr, dyn, st)

    plain = jax.device_get(solve(arrays, mdp.dynamics))
    padded = jax.device_get(solve(M.pad_demo_arrays(arrays), mdp.solve_dynamics))
    G = arrays.goals.shape[0]
    np.testing.assert_array_equal(padded.log_likelihood[:2], plain.log_likelihood)
    np.testing.assert_array_equal(padded.log_likelihood[2:], 0.0)  # empty demo slots
    np.testing.assert_array_equal(padded.values[:G, :H, :W], plain.values)
    np.testing.assert_array_equal(padded.num_iters[:G], plain.num_iters)
    assert np.all(padded.values[:G, H:, :] <= M.REACH) and np.all(
        padded.values[:G, :, W:] <= M.REACH
    )


def test_user_functions_crop_to_the_map():
    phi, pas, demos = _map(13, 10)
    mdp = rj.GridMDP(phi, pas, dtype=jnp.float64)
    assert mdp.bucket_shape == (16, 12)
    kw = dict(beta=0.5, step_cost=3.0)
    w = [-1.0, 0.5, 0.2]
    v = rj.soft_values(mdp, (9, 9), w, **kw)
    d = rj.state_visitation(mdp, demos[0], w, **kw)
    f = rj.expected_feature_counts(mdp, demos[0], w, **kw)
    assert v.values.shape == (13, 10) and d.shape == (13, 10)
    np.testing.assert_allclose(np.asarray(f), np.einsum("hw,hwd->d", d, phi), rtol=1e-12)

    @functools.partial(jax.jit, static_argnums=(1,))
    def plain_values(dyn, st):
        r = M.reward_map(dyn.features, 0.5 * jnp.asarray(w, dyn.features.dtype), 3.0)
        goal = M.goal_masks(jnp.asarray([[9, 9]]), (13, 10))[0]
        return M.soft_value_iteration(r, goal, dyn, st)

    plain = plain_values(mdp.dynamics, mdp.static()).values
    assert_same_numbers(v.values, np.where(plain > M.REACH, np.asarray(plain), -np.inf))
    # another tolerance is an argument of the same programs, with the numbers of a solve
    # that has it as a static number
    loose = rj.SolverOptions(tol=1e-2)
    with count_compiles() as n:
        v2 = rj.soft_values(mdp, (9, 9), w, options=loose, **kw)
        rj.state_visitation(mdp, demos[0], w, options=loose, **kw)
        rj.expected_feature_counts(mdp, demos[0], w, options=loose, **kw)
    assert n[0] == 0
    assert int(v2.num_iters) < int(v.num_iters)
    plain2 = plain_values(mdp.dynamics, mdp.static(loose))
    assert int(plain2.num_iters) == int(v2.num_iters)
    assert_same_numbers(
        v2.values, np.where(plain2.values > M.REACH, np.asarray(plain2.values), -np.inf)
    )


def test_posterior_in_a_bucket_compiles_nothing_new():
    """Maps of one bucket, other demonstration lengths, one more demonstration (same goal),
    another tolerance, another reward-space size: the first call compiles, the others do not."""
    space = rj.RewardSpace([-1, 0, 1], 3)
    prior = rj.priors.modified_uniform()
    calls = []
    for (H, W), n_demos, values in [((13, 10), 1, 3), ((14, 11), 1, 3), ((15, 9), 2, 3)]:
        phi, pas, demos = _map(H, W, seed=H)
        same_goal = rj.Demonstration(demos[0].cells[3:])
        calls.append((rj.GridMDP(phi, pas), [demos[0], same_goal][:n_demos], values))
    counts, posts = [], []
    for mdp, demos, _ in calls:
        with count_compiles() as n:
            posts.append(rj.discrete_posterior(mdp, demos, space, beta=0.4, prior=prior))
        counts.append(n[0])
    assert counts[1:] == [0, 0], counts
    # another tolerance is an argument of the same program, not a new one
    mdp, demos, _ = calls[0]
    with count_compiles() as n:
        loose = rj.discrete_posterior(
            mdp, demos, space, beta=0.4, prior=prior, options=rj.SolverOptions(tol=1e-3)
        )
    assert n[0] == 0
    assert loose.diagnostics.max_iters_used < posts[0].diagnostics.max_iters_used
    # as is another reward-space size, from a sub-batch per device up (64 -> 125 vectors)
    for values, compiled in [([-1, 0, 1, 2], None), ([-2, -1, 0, 1, 2], 0)]:
        with count_compiles() as n:
            rj.discrete_posterior(mdp, demos, rj.RewardSpace(values, 3), beta=0.4, prior=prior)
        assert compiled is None or n[0] == compiled
    np.testing.assert_allclose(loose.log_likelihood, posts[0].log_likelihood, rtol=1e-2)
    # and the numbers are those of the unpadded kernels (first call)
    mdp, demos, _ = calls[0]
    st = mdp.static()
    arrays = M.demo_arrays(mdp, demos)
    thetas = jnp.asarray(0.4 * space.weights, mdp.dtype)
    c = posts[0].step_cost

    def one(t):
        r = M.reward_map(mdp.dynamics.features, t, c)
        return M.demo_log_likelihood_plain(r, arrays, mdp.dynamics, st).log_likelihood

    want = np.asarray(jax.jit(jax.vmap(one))(thetas)).sum(-1)
    assert_same_numbers(posts[0].log_likelihood, want.astype(np.float64), dtype=want.dtype)


def test_demonstrations_of_any_length_up_to_the_floor_share_a_program():
    """Demonstrations of 5, 12 and 20 cells (three length buckets) to one goal share the
    padded length (at least ``DEMO_LENGTH_FLOOR`` cells): only the first posterior compiles,
    and each equals the float64 reference's log-likelihood."""
    import reference as ref

    rng = np.random.default_rng(5)
    phi = np.eye(2)[rng.integers(0, 2, (20, 20))]
    mdp = rj.GridMDP(phi)
    space = rj.RewardSpace([-1.0, 0.0], 2)
    counts = []
    for n in (5, 12, 20):
        demo = rj.Demonstration(np.array([(0, 20 - n + j) for j in range(n)]))
        with count_compiles() as k:
            post = rj.discrete_posterior(mdp, [demo], space, beta=0.5, prior=rj.priors.uniform())
        counts.append(k[0])
        w = space.weights[1]
        want = ref.demo_log_likelihood(phi, np.ones((20, 20), bool), w, 0.5, post.step_cost,
                                       [tuple(c) for c in demo.cells])  # fmt: skip
        np.testing.assert_allclose(post.log_likelihood[1], want, rtol=1e-5)
    assert counts[1:] == [0, 0], counts


def test_batch_log_likelihood_equals_one_vector_at_a_time():
    """Every (vector, goal) solve under one flat ``vmap`` (what the batched posterior runs)
    against the one-vector kernel vmapped over vectors (the goals vmapped inside): every field,
    with the goals' searches given and computed in the program."""
    phi, pas, demos = _map(13, 10)
    mdp = rj.GridMDP(phi, pas, dtype=jnp.float64)
    st, dyn = mdp.static(), mdp.solve_dynamics
    arrays = M.pad_demo_arrays(M.demo_arrays(mdp, demos))
    thetas = jnp.asarray([[-0.5, 0.25, 0.1], [0.3, -0.2, 0.0], [0.1, 0.1, -0.6]])
    reach = mdp.goal_reach_on_device(np.asarray(arrays.goals))

    @jax.jit
    def both(thetas, reach):
        rewards = jax.vmap(lambda t: M.reward_map(dyn.features, t, 3.0))(thetas)
        flat = M.batch_log_likelihood(rewards, arrays, dyn, st, reach=reach)
        flat_bfs = M.batch_log_likelihood(rewards, arrays, dyn, st)
        one = jax.vmap(lambda r: M.demo_log_likelihood_plain(r, arrays, dyn, st))(rewards)
        return flat, flat_bfs, one

    flat, flat_bfs, one = jax.device_get(both(thetas, reach))
    assert flat.log_likelihood.shape == (3, arrays.cells.shape[0])
    assert flat.values.shape == (3, arrays.goals.shape[0]) + mdp.bucket_shape
    for got in (flat, flat_bfs):
        for a, b in zip(got, one, strict=True):
            assert_same_numbers(a, b)
    assert np.all(one.converged) and np.all(np.isfinite(one.log_likelihood[:, :2]))


def test_user_functions_on_a_new_size_in_the_bucket_compile_nothing():
    """``soft_values``, ``state_visitation``, ``expected_feature_counts`` and
    ``simulate_demonstration`` on maps of one bucket (16 x 12): the first size compiles, the
    others compile nothing; the values are those of the in-program solve cropped on the device
    (the old path), the feature counts those of the cropped visitation."""
    kw = dict(beta=0.5, step_cost=3.0)
    w = [-1.0, 0.5, 0.2]
    counts = []
    for H, W in [(13, 10), (14, 11), (15, 9)]:
        phi, pas, demos = _map(H, W, seed=H)
        mdp = rj.GridMDP(phi, pas)
        with count_compiles() as n:
            v = rj.soft_values(mdp, (8, 8), w, **kw)
            vis = rj.state_visitation(mdp, demos[0], w, **kw)
            efc = rj.expected_feature_counts(mdp, demos[0], w, **kw)
            d = rj.simulate_demonstration(mdp, w, (0, 0), (8, 8), key=jax.random.PRNGKey(H), **kw)
        counts.append(n[0])
        assert v.values.shape == (H, W) and d.start == (0, 0) and d.goal == (8, 8)
        want = np.einsum("hw,hwd->d", np.asarray(vis, np.float64), phi)
        np.testing.assert_allclose(np.asarray(efc), want, rtol=1e-5)
    assert counts[1:] == [0, 0], counts
    st = mdp.static()
    raw = M.evaluate._values_jit(
        jnp.asarray(w, mdp.dtype),
        0.5,
        3.0,
        *M.evaluate._spec_args(mdp, mdp.solve_spec(st), jnp.asarray([8, 8], jnp.int32)),
    ).values[:H, :W]
    np.testing.assert_array_equal(v.values, jnp.where(raw > M.REACH, raw, -jnp.inf))


# slip 0.2 compiles its own draws (5 s): CI runs it, the default suite checks slip 0
@pytest.mark.parametrize("slip", [0.0, pytest.param(0.2, marks=pytest.mark.slow)])
def test_simulated_demonstration_on_the_bucket_is_the_unpadded_draw(slip):
    """The draw over the padded map and a bucketed step count against ``sample_paths`` on the
    cropped policy over exactly ``max_steps`` steps (the old path), key by key, with a
    ``max_steps`` that rejects some draws."""
    from rabrl_jax.engine.mdp import simulate as S

    phi, pas, _ = _map(7, 5, seed=3)
    mdp = rj.GridMDP(phi, pas, slip=slip)
    w, kw = np.array([-1.0, -2.0, -3.0]), dict(beta=2.0, step_cost=1.0)
    start, goal = (0, 0), (6, 4)
    logpi, _, _ = S.goal_policies_on_buckets(mdp, 2.0 * w[None], 1.0, goal, mdp.static())
    offsets = jnp.asarray(np.array(mdp.offsets, np.int32))
    outcomes = set()
    for T in (6, 7, 48):
        for i in range(6):
            key = jax.random.PRNGKey(i)
            want = None
            for k in jax.random.split(key, 2):
                cells, _, mask, reached = S.sample_paths(
                    jnp.asarray(logpi),
                    jnp.zeros(1, jnp.int32),
                    jnp.asarray(start),
                    jnp.asarray(goal),
                    k[None],
                    offsets,
                    T,
                    slip,
                )
                if bool(reached[0]):
                    want = np.asarray(cells[0, : int(np.asarray(mask[0]).sum()) + 1])
                    break
            try:
                got = rj.simulate_demonstration(
                    mdp, w, start, goal, key=key, max_steps=T, max_tries=2, **kw
                ).cells
            except ValueError:
                got = None
            outcomes.add(got is None)
            assert (got is None) == (want is None)
            if want is not None:
                np.testing.assert_array_equal(got, want)
    assert outcomes == {True, False}  # some draws were rejected, some kept


@pytest.mark.parametrize("n", [1, 5, 63, 64, 100])
def test_pairwise_sum_is_the_sum_in_any_batch(n):
    """The likelihood's sum over steps: the float64 sum within float32 rounding, and the same
    bits for a row whatever the batch it is computed in."""
    from rabrl_jax.engine.mdp.likelihood import pairwise_sum

    rng = np.random.default_rng(n)
    x = rng.normal(size=(81, n)).astype(np.float32)
    f = jax.jit(jax.vmap(pairwise_sum))
    got = np.asarray(f(x))
    np.testing.assert_allclose(got, x.astype(np.float64).sum(-1), rtol=1e-5, atol=1e-5 * n)
    for rows in (1, 9):
        np.testing.assert_array_equal(np.asarray(f(x[:rows])), got[:rows])
