"""Active demonstration queries (§11.2): exact enumeration, unseen terrain, determinism."""

import math

import jax
import numpy as np
import pytest
import reference as ref
from scipy.special import logsumexp

import rabrl_jax as rj
from rabrl_jax.engine.query_ranking import candidate_grid, suggest_demonstrations


def norm_entropy(p):
    p = np.asarray(p, float)
    nz = p[p > 0]
    return float(-(nz * np.log2(nz)).sum() / math.log2(p.size))


def test_gain_matches_exact_enumeration_on_a_corridor():
    """1x3 corridor, start (0, 0), goal (0, 2): every trajectory is 0 1 (0 1)^k 2, so the
    expected information gain is a sum over k, computed here with the float64 reference."""
    feat = np.array([[[1.0, 0.0], [0.0, 1.0], [1.0, 0.0]]])  # asphalt, mud, asphalt
    pas = np.ones((1, 3), bool)
    mdp = rj.GridMDP(feat, pas, connectivity=4, dtype=np.float64)
    space = rj.RewardSpace([-1.0, 0.0, 1.0], 2)
    beta = 1.0
    c = 1.5  # below the 4-move default: the corridor has at most 2 moves, r(0) + r(1) < 0
    prior = rj.priors.uniform()
    log_p0 = prior.log_prob(space)
    # exact: p(k | w) from the reference demonstrator; log p(k | w) is affine in k
    ks = np.arange(121)

    def demo(k):
        return [(0, 0), (0, 1)] + [(0, 0), (0, 1)] * k + [(0, 2)]

    ll0, ll1 = (
        np.array([ref.demo_log_likelihood(feat, pas, w, beta, c, demo(k), connectivity=4)
                  for w in space.weights])
        for k in (0, 1)
    )  # fmt: skip
    ll = ll0[:, None] + ks[None] * (ll1 - ll0)[:, None]  # [N, k]
    assert np.all(logsumexp(ll, axis=1) > -1e-9)  # the enumeration holds all the mass
    p_k = np.exp(logsumexp(log_p0[:, None] + ll, axis=0))  # p(xi | q)
    post_k = log_p0[:, None] + ll
    post_k = np.exp(post_k - logsumexp(post_k, axis=0))  # [N, k]
    digits = np.array(np.unravel_index(np.arange(space.size), (3, 3))).T
    p0 = np.exp(log_p0)

    def marg_h(p, d):
        return norm_entropy([p[digits[:, d] == v].sum() for v in range(3)])

    exact = np.array(
        [marg_h(p0, d) - sum(p_k[k] * marg_h(post_k[:, k], d) for k in ks) for d in (0, 1)]
    )
    post0 = rj.Posterior.from_prior(space, beta=beta, step_cost=c, prior=prior)
    (q,) = suggest_demonstrations(
        mdp, post0, [((0, 0), (0, 2))], num_samples=4000, key=jax.random.key(3), max_steps=200
    )
    assert q.truncated == 0.0
    assert np.all(exact > 0.01)
    np.testing.assert_array_less(np.abs(q.gain - exact), 4 * q.gain_se + 1e-3)


def rooms():
    """Room L (rows 0-6, cols 0-7) and room R (cols 12-19) joined by a 3-wide mud corridor
    (rows 2-4, cols 8-11) and a longer asphalt lane (row 0); an isolated grass room B
    (rows 8-12, cols 0-9) and an isolated 1-wide asphalt corridor C (row 10, cols 11-19).
    Terrains: grass 0, asphalt 1, mud 2 (only in the corridor)."""
    H, W = 13, 20
    lab = np.zeros((H, W), int)
    pas = np.ones((H, W), bool)
    lab[0, :] = lab[3, :] = lab[10, :] = 1
    lab[2:5, 8:12] = 2
    pas[1:2, 8:12] = pas[5:7, 8:12] = False
    pas[7, :] = False
    pas[8:13, 10] = False
    pas[8:10, 11:] = pas[11:13, 11:] = False
    return rj.GridMDP(np.eye(3)[lab], pas), lab


CANDIDATES = [((8, 0), (12, 9)), ((10, 11), (10, 19)), ((3, 1), (3, 18)), ((0, 0), (6, 7))]


def test_unseen_terrain_candidate_ranks_first():
    mdp, lab = rooms()
    demo = rj.Demonstration([(3, c) for c in range(8)])  # room L, on asphalt: no mud
    space = rj.RewardSpace([-2.0, -1.0, 0.0, 1.0], 3)
    post = rj.discrete_posterior(mdp, [demo], space, beta=1.0, prior=rj.priors.modified_uniform())
    ranked = suggest_demonstrations(mdp, post, CANDIDATES, key=jax.random.key(0), num_samples=64)
    first = ranked[0]
    assert (first.start, first.goal) == ((3, 1), (3, 18))
    assert first.gain[2] > 0.1 and first.gain[2] > 4 * first.gain_se[2]
    assert first.score == pytest.approx(first.gain[2])  # epsilon 0.01 flags mud only
    for q in ranked[1:]:
        assert abs(q.gain[2]) < 0.01  # mud is out of reach (rooms B, C) or hardly reached (L)
    corridor = next(q for q in ranked if q.start == (10, 11))
    assert abs(corridor.gain[0]) < 0.01 and corridor.gain[2] == pytest.approx(0.0, abs=1e-6)
    for q in ranked:
        for p in q.paths:
            assert tuple(p[0]) == q.start and tuple(p[-1]) == q.goal
            assert np.all(mdp.passable_np[p[:, 0], p[:, 1]])
    # determinism: the same key gives the same draws, a different key other draws
    again = suggest_demonstrations(mdp, post, CANDIDATES, key=jax.random.key(0), num_samples=64)
    assert [(q.start, q.goal) for q in again] == [(q.start, q.goal) for q in ranked]
    for a, b in zip(again, ranked, strict=True):
        np.testing.assert_array_equal(a.gain, b.gain)
    other = suggest_demonstrations(mdp, post, CANDIDATES, key=jax.random.key(1), num_samples=64)
    assert (other[0].start, other[0].goal) == ((3, 1), (3, 18))
    assert not np.array_equal(other[0].gain, first.gain)


def test_candidate_grid_and_errors():
    mdp, _ = rooms()
    cands = candidate_grid(mdp)
    assert cands
    for s, g in cands:
        assert mdp.passable_np[s] and mdp.passable_np[g] and s != g
    space = rj.RewardSpace([-1.0, 1.0], 3)
    prior = rj.Posterior.from_prior(
        space, beta=0.5, step_cost=rj.default_step_cost(mdp, space, 0.5), prior=rj.priors.uniform()
    )
    kw = dict(key=jax.random.key(0), num_samples=4)
    with pytest.raises(ValueError, match="cannot be reached"):
        suggest_demonstrations(mdp, prior, [((0, 0), (12, 0))], **kw)
    with pytest.raises(ValueError, match="impassable"):
        suggest_demonstrations(mdp, prior, [((7, 0), (0, 0))], **kw)
    with pytest.raises(ValueError, match="off the"):
        suggest_demonstrations(mdp, prior, [((0, 0), (0, 40))], **kw)
    with pytest.raises(ValueError, match="same cell"):
        suggest_demonstrations(mdp, prior, [((0, 0), (0, 0))], **kw)
    with pytest.raises(ValueError, match="key"):
        suggest_demonstrations(mdp, prior, [((0, 0), (0, 3))], **{**kw, "key": "seven"})
    with pytest.raises(ValueError, match="features"):
        suggest_demonstrations(mdp, prior, [((0, 0), (0, 3))], features=[5], **kw)
    with pytest.raises(TypeError, match="Posterior"):
        suggest_demonstrations(mdp, prior.support(), [((0, 0), (0, 3))], **kw)


def test_simulated_demonstrations_follow_the_demonstrator():
    """On the 1x3 corridor the number of back-steps k has P(k) = (1 - q) q^k with q the
    reference policy's probability of stepping back from the middle cell."""
    feat = np.array([[[1.0, 0.0], [0.0, 1.0], [1.0, 0.0]]])
    pas = np.ones((1, 3), bool)
    mdp = rj.GridMDP(feat, pas, connectivity=4, dtype=np.float64)
    w, beta, c = np.array([1.0, 0.0]), 1.0, 1.5
    ll0 = ref.demo_log_likelihood(feat, pas, w, beta, c, [(0, 0), (0, 1), (0, 2)], connectivity=4)
    q = 1.0 - math.exp(ll0)
    keys = jax.random.split(jax.random.key(7), 80)
    ks = []
    for k in keys:
        d = rj.simulate_demonstration(mdp, w, (0, 0), (0, 2), beta=beta, step_cost=c, key=k)
        assert d.start == (0, 0) and d.goal == (0, 2)
        ks.append((len(d) - 3) // 2)
    n0 = np.mean(np.array(ks) == 0)
    assert abs(n0 - (1 - q)) < 4 * math.sqrt(q * (1 - q) / len(ks))
    assert np.mean(ks) == pytest.approx(q / (1 - q), rel=0.4)


def test_a_new_map_size_in_the_bucket_compiles_nothing_and_keeps_the_numbers(monkeypatch):
    """Maps of one bucket (16 x 12), one support size (not a bucket) and ``max_steps``: the
    first size compiles, the others compile nothing; every field equals the draw on the
    cropped policy over exactly ``max_steps`` steps (the unbucketed path), truncated draws
    included."""
    from compiles import count_compiles

    from rabrl_jax.engine import query_ranking as qr

    space = rj.RewardSpace([-3.0, -2.5, -2.0], 2)  # 9 vectors, padded to 32 for the draws
    counts, runs = [], []
    for H, W in [(13, 10), (14, 11), (15, 9)]:
        rng = np.random.default_rng(H)
        mdp = rj.GridMDP(np.eye(2)[rng.integers(0, 2, (H, W))])
        post = rj.Posterior.from_prior(space, beta=1.0, step_cost=1.0, prior=rj.priors.uniform())
        cand = [((0, 0), (H - 1, W - 1)), ((H - 1, 0), (0, W - 1))]
        run = lambda mdp=mdp, post=post, cand=cand: suggest_demonstrations(  # noqa: E731
            mdp, post, cand, num_samples=8, key=jax.random.key(1), max_steps=14
        )
        with count_compiles() as n:
            got = run()
        counts.append(n[0])
        runs.append((got, run))
    assert counts[1:] == [0, 0], counts
    monkeypatch.setattr(qr, "bucketed_draw", lambda logpi, T, count: (logpi, T))  # unpadded
    truncated = []
    for got, run in runs[:2]:
        for a, b in zip(got, run(), strict=True):
            assert (a.start, a.goal, a.mean_length, a.truncated) == (
                b.start, b.goal, b.mean_length, b.truncated,
            )  # fmt: skip
            for fa, fb in zip(a[2:6], b[2:6], strict=True):  # the sums' rounding may differ
                np.testing.assert_allclose(fa, fb, rtol=1e-6, atol=1e-9)
            for pa, pb in zip(a.paths, b.paths, strict=True):
                np.testing.assert_array_equal(pa, pb)
            truncated.append(a.truncated)
    assert max(truncated) > 0 and min(truncated) < 1  # some draws cut at max_steps, some not


def test_a_new_support_size_compiles_nothing():
    """Supports of 4, 9, 16, 36 and 64 vectors (an active-learning loop's shrinking support)
    run on slices of :data:`SUPPORT_FLOOR` vectors: after the first call no program
    compiles, whether the support spans one slice or two; the padding vectors are never
    drawn, and the draws follow the support's probabilities."""
    from compiles import count_compiles

    from rabrl_jax.engine import query_ranking as qr
    from rabrl_jax.engine.query_ranking import SUPPORT_FLOOR, policy_slice, support_count

    assert support_count(3) == support_count(SUPPORT_FLOOR) == SUPPORT_FLOOR
    assert support_count(SUPPORT_FLOOR + 1) == 2 * SUPPORT_FLOOR
    # policy slices: the floor up to 32x32, a slice of about the same work on larger maps
    sides = [(9, 11), (32, 32), (40, 40), (64, 64), (50, 88)]
    got = [policy_slice(rj.GridMDP(np.zeros((h, w, 2)))) for h, w in sides]
    assert got == [SUPPORT_FLOOR, SUPPORT_FLOOR, 8, 8, 4]
    rng = np.random.default_rng(4)
    mdp = rj.GridMDP(np.eye(2)[rng.integers(0, 2, (9, 11))])
    cand = [((0, 0), (8, 10)), ((8, 0), (0, 10))]
    counts = []
    sizes = [[-3.0, -2.5, -2.0], [-3.0, -2.0], [-3.0, -2.5, -2.0, -1.5]]  # 9, 4, 16 vectors
    sizes += [list(np.linspace(-3.0, -1.5, 6)), list(np.linspace(-3.0, -1.5, 8))]  # 36, 64
    for values in sizes:
        space = rj.RewardSpace(values, 2)
        post = rj.Posterior.from_prior(space, beta=1.0, step_cost=1.0, prior=rj.priors.uniform())
        with count_compiles() as n:
            got = suggest_demonstrations(mdp, post, cand, num_samples=6, key=jax.random.key(2))
        counts.append(n[0])
        assert all(np.all(np.isfinite(q.gain)) for q in got)
    assert counts[0] > 0 and counts[1:] == [0, 0, 0, 0], counts
    draw = qr._support_draw(jax.random.key(0), np.log([0.25, 0.75]), 4000)
    assert set(np.unique(draw)) == {0, 1}
    assert abs(draw.mean() - 0.75) < 4 * math.sqrt(0.75 * 0.25 / 4000)
    # over three slices: each vector drawn at its probability (a chi-square bound)
    p = np.random.default_rng(0).dirichlet(np.ones(70))
    draw = qr._support_draw(jax.random.key(1), np.log(p), 20000)
    seen = np.bincount(draw, minlength=70)
    assert draw.max() < 70 and np.sum((seen - 20000 * p) ** 2 / (20000 * p)) < 70 + 6 * 12


def test_policies_in_slices_are_the_policies_in_one_call():
    """The query's policies solved in slices of 4 or 32 vectors equal one call on all of them
    (bit for bit: every vector's solve is its own under the vmap)."""
    from rabrl_jax.engine.mdp import simulate as S

    rng = np.random.default_rng(4)
    mdp = rj.GridMDP(np.eye(2)[rng.integers(0, 2, (9, 11))])
    thetas = rj.RewardSpace(list(np.linspace(-3.0, -1.5, 6)), 2).weights  # 36 vectors
    whole = S.goal_policies_on_buckets(mdp, thetas, 1.0, (8, 10), mdp.static())
    for size in (4, 32):
        sliced = S.goal_policies_on_buckets(mdp, thetas, 1.0, (8, 10), mdp.static(), size)
        for a, b in zip(sliced, whole, strict=True):
            np.testing.assert_array_equal(a, b)


def test_fractional_features_and_max_steps_are_refused_not_truncated():
    # features=[1.7] was read as [1], features=['mud'] raised int()'s error, max_steps=2.5 was
    # read as 2
    mdp, _ = rooms()
    space = rj.RewardSpace([-1.0, 1.0], 3)
    kw = dict(key=jax.random.key(0), num_samples=4)
    cand = [((0, 0), (0, 3))]
    prior = rj.Posterior.from_prior(
        space, beta=0.5, step_cost=rj.default_step_cost(mdp, space, 0.5), prior=rj.priors.uniform()
    )
    for features in ([1.7], ["mud"], [True]):
        with pytest.raises(ValueError, match=r"features must be indices in 0..2, got"):
            suggest_demonstrations(mdp, prior, cand, features=features, **kw)
    for steps in (2.5, 0, -3):
        with pytest.raises(ValueError, match="max_steps must be a positive integer"):
            suggest_demonstrations(mdp, prior, cand, max_steps=steps, **kw)
    (q,) = suggest_demonstrations(mdp, prior, cand, features=np.array([1]), max_steps=9.0, **kw)
    assert np.isfinite(q.score)
