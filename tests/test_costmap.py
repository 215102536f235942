"""Costmaps from learned weights (§7)."""

import numpy as np
import pytest

import rabrl_jax as rj
from rabrl_jax.nav.costmap import costmap


def small_mdp():
    lab = np.array([[0, 1, 1, 2], [0, 0, 1, 2], [2, 0, 1, 1]])
    pas = np.ones(lab.shape, bool)
    pas[1, 3] = False
    return rj.GridMDP(np.eye(3)[lab], pas, resolution=0.25, origin=(1.0, -2.0))


def test_costmap_values():
    mdp = small_mdp()
    w = np.array([-1.0, 1.0, -2.0])
    cost = costmap(mdp, w, c_min=1.0, reference=1.0)
    assert cost[0, 1] == pytest.approx(1.0)  # asphalt
    assert cost[0, 0] == pytest.approx(3.0)  # grass
    assert cost[0, 3] == pytest.approx(4.0)  # mud
    assert np.isinf(cost[1, 3])
    # default reference: the best passable cell costs c_min
    cost2 = costmap(mdp, w, c_min=0.5)
    assert np.nanmin(np.where(np.isfinite(cost2), cost2, np.nan)) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="shape"):
        costmap(mdp, [1.0, 2.0])
    with pytest.raises(ValueError, match="c_min"):
        costmap(mdp, w, c_min=0.0)


@pytest.mark.parametrize("reference", [None, 0.5])
@pytest.mark.parametrize("with_unknown", [False, True])
def test_costmaps_is_costmap_of_each_vector(reference, with_unknown):
    """costmaps [K, H, W] against a plain loop over cells of §7's formula, per vector."""
    mdp = small_mdp()
    rng = np.random.default_rng(1)
    w = rng.choice([-2.0, -1.0, 0.0, 1.0], size=(4, 3))
    unknown = np.zeros(mdp.shape, bool)
    unknown[2, :2] = with_unknown
    maps = rj.costmaps(mdp, w, c_min=0.5, reference=reference, unknown=unknown)
    assert maps.shape == (4, *mdp.shape)
    phi, pas = mdp.features_np, mdp.passable_np
    for k, wk in enumerate(w):
        r = np.array([[wk.min() if unknown[i, j] else phi[i, j] @ wk for j in range(4)]
                      for i in range(3)])  # fmt: skip
        ref = r[pas].max() if reference is None else reference
        for i in range(3):
            for j in range(4):
                want = max(ref - r[i, j], 0.0) + 0.5 if pas[i, j] else np.inf
                assert maps[k, i, j] == pytest.approx(want, rel=1e-12)
        np.testing.assert_array_equal(
            costmap(mdp, wk, c_min=0.5, reference=reference, unknown=unknown), maps[k]
        )
    ids = np.array([0, 7, 9, 5])  # flat cells, an obstacle among them
    at = rj.costmaps(mdp, w, c_min=0.5, reference=reference, unknown=unknown, cells=ids)
    np.testing.assert_array_equal(at, maps.reshape(4, -1)[:, ids])
    with pytest.raises(ValueError, match=r"\[K, D\]"):
        rj.costmaps(mdp, w[0])


def test_costmaps_cells_must_be_flat_indices_of_the_map():
    # cells=[-1] read the last cell, [1.5] cell 1, [12] raised a bare IndexError
    mdp = small_mdp()
    w = np.array([[0.0, 1.0, -1.0]])
    full = rj.costmaps(mdp, w)[0].ravel()
    np.testing.assert_array_equal(rj.costmaps(mdp, w, cells=[0, 11, 5])[0], full[[0, 11, 5]])
    np.testing.assert_array_equal(rj.costmaps(mdp, w, cells=np.array([2.0]))[0], full[[2]])
    for bad in ([-1], [12], [0, 40]):
        with pytest.raises(ValueError, match=r"flat indices row \* W \+ col in 0..11"):
            rj.costmaps(mdp, w, cells=bad)
    with pytest.raises(ValueError, match=r"must be integer flat indices row \* W \+ col, got"):
        rj.costmaps(mdp, w, cells=[1.5])
