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
