"""The path-risk model (§11.1): exact CVaR, quantiles, the cost model against the costmaps,
path costs by hand."""

import numpy as np
import pytest
from risk_maps import SUPPORT, ru_cvar, two_route_map

import rabrl_jax as rj
from rabrl_jax.nav.path_risk import (
    cost_model,
    cvar,
    discrete_quantile,
    move_basis,
    path_costs,
    support_reference,
    unknown_cells,
)


def test_cvar_matches_rockafellar_uryasev():
    rng = np.random.default_rng(0)
    for _ in range(50):
        K = int(rng.integers(1, 9))
        c = rng.normal(size=K) * 5
        p = rng.dirichlet(np.ones(K))
        for a in (0.01, 0.1, 0.37, 0.5, 0.99, 1.0):
            assert cvar(c, p, a) == pytest.approx(ru_cvar(c, p, a), abs=1e-9)
        assert cvar(c, p, 1.0) == pytest.approx(float(p @ c))
        assert cvar(c, p, 1e-9) == pytest.approx(float(c.max()))
    with pytest.raises(ValueError, match="alpha"):
        cvar([1.0], [1.0], 0.0)


def test_discrete_quantile():
    v, p = [3.0, 1.0, 2.0], [0.2, 0.5, 0.3]
    assert discrete_quantile(v, p, 0.05) == 1.0
    assert discrete_quantile(v, p, 0.5) == 1.0
    assert discrete_quantile(v, p, 0.51) == 2.0
    assert discrete_quantile(v, p, 0.95) == 3.0


def test_path_costs_by_hand_and_errors():
    mdp = two_route_map()
    short = [(2, c) for c in range(7)]
    np.testing.assert_allclose(path_costs(mdp, SUPPORT[0], short, reference=0.0), [6.0, 26.0])
    np.testing.assert_allclose(
        path_costs(mdp, SUPPORT[0], short, reference=0.0, move_cost="mean"), [6.0, 26.0]
    )
    with pytest.raises(ValueError, match="obstacle"):
        path_costs(mdp, SUPPORT[0], [(2, 0), (1, 0), (1, 1)])
    with pytest.raises(ValueError, match="not a move"):
        path_costs(mdp, SUPPORT[0], [(2, 0), (2, 2)])
    with pytest.raises(ValueError, match="path cells must be integer"):
        path_costs(mdp, SUPPORT[0], [(2, 0), (2, 0.5)])
    np.testing.assert_array_equal(
        path_costs(mdp, SUPPORT[0], np.array(short, float), reference=0.0), [6.0, 26.0]
    )


@pytest.mark.parametrize(
    "features, reference, unknown_reward, linear",
    [
        ("one-hot", None, None, False),  # 3 feature vectors: fewer than the D + 1 of [1, phi]
        ("one-hot", 0.5, None, False),  # clipped costmaps: one indicator per feature vector
        ("mixed", None, -0.7, True),  # linear basis [1, phi], a given unknown reward
        ("mixed", -1.0, None, False),  # clipped, continuous features
    ],
)
def test_cost_model_is_the_costmaps(features, reference, unknown_reward, linear):
    """On every passable cell, ``coef . basis(s)`` equals rabrl_jax.costmap of each vector."""
    rng = np.random.default_rng(7)
    H, W, D = 6, 7, 3
    feat = np.eye(D)[rng.integers(0, D, (H, W))]
    if features == "mixed":
        feat = rng.dirichlet(np.ones(D), size=(H, W))
    pas = rng.random((H, W)) > 0.2
    unknown = np.zeros((H, W), bool)
    unknown[1:3, 2:5] = True
    mdp = rj.GridMDP(feat, pas)
    w = rng.choice([-3.0, -1.0, 0.0, 1.0], size=(5, D))
    unk = unknown_cells(mdp, unknown)
    ref = support_reference(mdp, w, unk) if reference is None else reference
    model = cost_model(mdp, w, c_min=1.0, reference=ref, unknown=unk, unknown_reward=unknown_reward)
    assert model.linear == linear
    ids = np.nonzero(pas.ravel())[0]
    basis = move_basis(model, ids, ids, np.ones(ids.size), "entered").toarray()  # [N, m]
    mine = model.coef @ basis.T  # [K, N]
    maps = [
        rj.costmap(mdp, wk, reference=ref, unknown=unknown, unknown_reward=unknown_reward)
        for wk in w
    ]
    np.testing.assert_allclose(mine, np.stack(maps).reshape(len(w), -1)[:, ids], rtol=1e-12)
