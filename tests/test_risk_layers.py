"""Risk layers (§11.1): the cell CVaR and cost-entropy layers against plain loops, the
subadditivity bound against the exact path CVaR, and the files as nav2 reads them."""

import dataclasses
import math

import numpy as np
import pytest
from PIL import Image
from reference import random_walk_demo
from risk_maps import ru_cvar, village_like
from test_costmap_files import nav2_map_server_raw

import rabrl_jax as rj
from rabrl_jax.nav.path_risk import cvar, path_costs
from rabrl_jax.nav.risk_layers import cvar_costmap, save_risk_layers, uncertainty_costmap


def unseen_mask(mdp):
    u = np.zeros(mdp.shape, bool)
    u[9, 8:12] = True  # a strip perception never observed
    return u


@pytest.fixture(scope="module")
def posterior():
    mdp, _ = village_like()
    demo = rj.Demonstration([(2, c) for c in range(12)])
    space = rj.RewardSpace([-2.0, -1.0, 0.0, 1.0], 3)
    return rj.discrete_posterior(mdp, [demo], space, beta=0.5, prior=rj.priors.modified_uniform())


def loop_costs(mdp, sup, unknown):
    """``[K, H, W]``: one rj.costmap per support vector, the CVaR planner's reference."""
    from rabrl_jax.nav.path_risk import support_reference, unknown_cells

    ref = support_reference(mdp, sup.weights, unknown_cells(mdp, unknown))
    return np.stack([rj.costmap(mdp, w, reference=ref, unknown=unknown) for w in sup.weights])


def loop_entropy(values, prob):
    """Plain loop: group equal values, entropy over log(number of values)."""
    mass = {}
    for v, p in zip(values, prob, strict=True):
        key = round(float(v), 9)
        mass[key] = mass.get(key, 0.0) + float(p)
    if len(mass) == 1:
        return 0.0
    h = -sum(q * math.log(q) for q in mass.values() if q > 0)
    return h / math.log(len(mass))


@pytest.mark.parametrize("alpha", [0.05, 0.3, 1.0])
@pytest.mark.parametrize("with_unknown", [False, True])
def test_cell_cvar_against_a_loop_over_weight_vectors(posterior, alpha, with_unknown):
    mdp, _ = village_like()
    unk = unseen_mask(mdp) if with_unknown else None
    layer = cvar_costmap(mdp, posterior, alpha=alpha, unknown=unk)
    sup = posterior.support()
    costs = loop_costs(mdp, sup, unk)
    H, W = mdp.shape
    for r in range(H):
        for c in range(W):
            if not mdp.passable_np[r, c]:
                assert layer.cost[r, c] == np.inf
                continue
            want = ru_cvar(costs[:, r, c], sup.prob, alpha)
            assert layer.cost[r, c] == pytest.approx(want, rel=1e-9)
    assert layer.resolution == 0.5 and layer.origin == (1.0, 2.0)
    assert layer.unknown.tolist() == (np.zeros(mdp.shape, bool) if unk is None else unk).tolist()
    if alpha == 1.0:  # the posterior mean cost
        np.testing.assert_allclose(layer.cost, np.tensordot(sup.prob, costs, 1), rtol=1e-9)


def test_cell_entropy_against_a_loop_and_the_marginal_entropy(posterior):
    mdp, lab = village_like()
    unk = unseen_mask(mdp)
    layer = uncertainty_costmap(mdp, posterior, unknown=unk)
    sup = posterior.support()
    costs = loop_costs(mdp, sup, unk)
    for r, c in np.argwhere(mdp.passable_np):
        want = loop_entropy(costs[:, r, c], sup.prob)
        assert layer.cost[r, c] == pytest.approx(want, abs=1e-12)
    assert np.all(np.isinf(layer.cost[~mdp.passable_np]))
    # one-hot cells: the cost is one-to-one in w_i, the layer is H(w_i) of (3.14)
    h = posterior.entropy()
    known = mdp.passable_np & ~unk
    for i in range(3):
        np.testing.assert_allclose(layer.cost[known & (lab == i)], h[i], atol=1e-9)
    assert h[2] > 0.99 and layer.cost[6, 5] > 0.99  # mud: never demonstrated


def test_point_mass_and_two_point_supports():
    mdp, lab = village_like()
    w = np.array([[0.0, 1.0, -1.0]])
    flat = uncertainty_costmap(mdp, (w, np.ones(1)))
    assert np.all(flat.cost[mdp.passable_np] == 0.0)
    # two vectors that differ in mud only, each with mass 1/2: mud is maximally uncertain
    two = np.array([[0.0, 1.0, -1.0], [0.0, 1.0, -2.0]])
    u = uncertainty_costmap(mdp, (two, np.array([0.5, 0.5])))
    assert np.all(u.cost[lab == 2] == pytest.approx(1.0))
    assert np.all(u.cost[mdp.passable_np & (lab != 2)] == 0.0)
    # the same two vectors with 0.9 / 0.1: H(0.9, 0.1) / log 2
    u = uncertainty_costmap(mdp, (two, np.array([0.9, 0.1])))
    hb = -(0.9 * math.log(0.9) + 0.1 * math.log(0.1)) / math.log(2)
    np.testing.assert_allclose(u.cost[lab == 2], hb, rtol=1e-12)
    # and the CVaR layer on the point mass is the costmap of that vector
    cv = cvar_costmap(mdp, (w, np.ones(1)), alpha=0.2)
    np.testing.assert_allclose(cv.cost, rj.costmap(mdp, w[0], reference=1.0), rtol=1e-12)


def test_bins_merge_a_sampled_support():
    mdp, lab = village_like()
    rng = np.random.default_rng(1)
    samples = np.column_stack(
        [np.full(40, 0.02), rng.normal(1.0, 0.05, 40), rng.uniform(-2.4, 0.4, 40)]
    )
    res = rj.Support.from_samples(samples)
    raw = uncertainty_costmap(mdp, res)
    assert np.all(raw.cost[lab == 1] == pytest.approx(1.0))  # 40 distinct values, uniform
    binned = uncertainty_costmap(mdp, res, bins=[-2.0, -1.0, 0.0, 1.0])
    assert np.all(binned.cost[mdp.passable_np & (lab == 0)] == 0.0)  # grass 0.02 -> bin 0
    assert np.all(binned.cost[lab == 1] == 0.0)  # asphalt ~1 -> bin 1
    snapped = np.array([-2.0, -1.0, 0.0, 1.0])[
        np.searchsorted([-1.5, -0.5, 0.5], samples[:, 2], side="right")
    ]
    _, counts = np.unique(snapped, return_counts=True)
    want = loop_entropy(np.repeat(np.arange(counts.size), counts), np.full(40, 1 / 40))
    np.testing.assert_allclose(binned.cost[lab == 2], want, rtol=1e-12)
    # an MCMC result is its samples, equally weighted
    from rabrl_jax.engine.mcmc import MCMCResult

    mc = MCMCResult.from_samples(samples)
    np.testing.assert_array_equal(
        uncertainty_costmap(mdp, mc, bins=[-2, -1, 0, 1]).cost, binned.cost
    )
    np.testing.assert_allclose(
        cvar_costmap(mdp, mc, alpha=0.25).cost, cvar_costmap(mdp, res, alpha=0.25).cost, rtol=1e-12
    )


@pytest.mark.parametrize("alpha", [0.1, 0.5])
def test_summed_cell_cvar_bounds_the_path_cvar(posterior, alpha):
    mdp, _ = village_like()
    unk = unseen_mask(mdp)
    layer = cvar_costmap(mdp, posterior, alpha=alpha, unknown=unk).cost
    sup = posterior.support()
    rng = np.random.default_rng(0)
    gaps = []
    for length in (2, 5, 12, 25, 40):
        for _ in range(4):
            path = random_walk_demo(mdp.passable_np, rng, length)
            steps = np.hypot(*np.diff(path, axis=0).T)
            bound = float(np.sum(steps * layer[path[1:, 0], path[1:, 1]]))
            exact = rj.monitor_plan(mdp, posterior, path, alpha=alpha, unknown=unk).cost_cvar
            assert bound >= exact - 1e-9 * bound
            # the endpoint-mean convention of rj.plan: the same bound
            half = 0.5 * (layer[path[1:, 0], path[1:, 1]] + layer[path[:-1, 0], path[:-1, 1]])
            c_mean = path_costs(mdp, sup.weights, path, move_cost="mean", unknown=unk)
            assert float(np.sum(steps * half)) >= cvar(c_mean, sup.prob, alpha) - 1e-9
            gaps.append(bound - exact)
    assert max(gaps) > 1e-3  # the bound is not always tight (grass and mud both uncertain)
    # one move: CVaR(l X) = l CVaR(X), the bound is exact
    one = np.array([(8, 1), (7, 2)])
    rep = rj.monitor_plan(mdp, posterior, one, alpha=alpha, unknown=unk)
    assert rep.cost_cvar == pytest.approx(math.sqrt(2) * layer[7, 2], rel=1e-12)


def test_bad_inputs_are_refused_before_any_work(posterior):
    mdp, _ = village_like()
    for a in (0.0, -0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="alpha must be in"):
            cvar_costmap(mdp, posterior, alpha=a)
    two = dataclasses.replace(
        posterior,
        beta=np.array([0.5, 1.0]),
        log_prob=np.stack([posterior.log_prob, posterior.log_prob]),
    )
    for f in (lambda p: cvar_costmap(mdp, p, alpha=0.1), lambda p: uncertainty_costmap(mdp, p)):
        with pytest.raises(ValueError, match="several betas"):
            f(two)
    with pytest.raises(ValueError, match=r"expected \[K, 3\]"):
        cvar_costmap(mdp, (np.zeros((2, 2)), np.ones(2)), alpha=0.1)
    with pytest.raises(ValueError, match="unknown must be an"):
        uncertainty_costmap(mdp, posterior, unknown=np.zeros((3, 3), bool))
    with pytest.raises(ValueError, match="bool"):
        cvar_costmap(mdp, posterior, alpha=0.1, unknown=np.zeros(mdp.shape))
    with pytest.raises(ValueError, match="bins"):
        uncertainty_costmap(mdp, posterior, bins=[1.0, 0.0])
    with pytest.raises(ValueError, match="c_min"):
        cvar_costmap(mdp, posterior, alpha=0.1, c_min=0.0)
    with pytest.raises(TypeError, match="posterior must be"):
        cvar_costmap(mdp, object(), alpha=0.1)


def test_files_read_as_nav2_reads_them(posterior, tmp_path):
    mdp, lab = village_like()
    unk = unseen_mask(mdp)
    y_cvar, y_unc = save_risk_layers(tmp_path, mdp, posterior, alpha=0.1, unknown=unk)
    assert (y_cvar.name, y_unc.name) == ("costmap_cvar.yaml", "costmap_uncertainty.yaml")
    cv = cvar_costmap(mdp, posterior, alpha=0.1, unknown=unk)
    un = uncertainty_costmap(mdp, posterior, unknown=unk)
    trav = mdp.passable_np & ~unk
    for ypath, layer in ((y_cvar, cv), (y_unc, un)):
        img = np.asarray(Image.open(ypath.with_suffix(".pgm")))[::-1]
        occ = nav2_map_server_raw(img)
        assert np.all(occ[~mdp.passable_np] == 100) and np.all(occ[unk] == -1)
        assert np.all((occ[trav] >= 0) & (occ[trav] <= 99))
        back = rj.load_costmap(ypath)
        assert back.unknown.tolist() == unk.tolist()
        assert np.all(np.isinf(back.cost[~mdp.passable_np]))
        c = layer.cost[trav]
        step = (c.max() - c.min()) / 99 if layer is cv else 1 / 99
        np.testing.assert_allclose(back.cost[trav], c, atol=step / 2 + 1e-12)
    img = np.asarray(Image.open(y_unc.with_suffix(".pgm")))[::-1]
    np.testing.assert_array_equal(img[trav], np.rint(99 * un.cost[trav]))  # 0 sure, 99 maximal
    assert img[6, 5] == 99


def test_save_costmap_value_range(tmp_path):
    cost = np.array([[0.0, 0.5], [1.0, np.inf]])
    y = rj.save_costmap(tmp_path / "u", cost, value_range=(0.0, 1.0))
    img = np.asarray(Image.open(y.with_suffix(".pgm")))[::-1]
    assert img.tolist() == [[0, 50], [99, 100]]  # np.rint(99 * 0.5) = np.rint(49.5) = 50
    back = rj.load_costmap(y)
    np.testing.assert_allclose(back.cost[:2, :2].ravel()[:3], [0.0, 50 / 99, 1.0])
    with pytest.raises(ValueError, match="outside value_range"):
        rj.save_costmap(tmp_path / "v", cost, value_range=(0.1, 1.0))
    with pytest.raises(ValueError, match="lo < hi"):
        rj.save_costmap(tmp_path / "v", cost, value_range=(1.0, 1.0))
    with pytest.raises(ValueError, match="positive"):  # without a range: costs must be > 0
        rj.save_costmap(tmp_path / "v", cost)
