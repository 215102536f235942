"""Execution settings (engine/budget.py): what a wrong setting is told."""

import numpy as np
import pytest

import rabrl_jax as rj


def test_progress_that_is_no_bar_is_refused_before_the_solve():
    # progress="yes" reached the solve: AttributeError 'str' object has no attribute 'update'
    with pytest.raises(ValueError, match=r"progress must be True, False or a tqdm-like object"):
        rj.ExecutionSettings(progress="yes")
    mdp = rj.GridMDP(np.eye(2)[[[0, 1, 0]]])
    demo = rj.Demonstration([(0, 0), (0, 1), (0, 2)])
    space = rj.RewardSpace([-1.0, 0.0, 1.0], 2)
    with pytest.raises(ValueError, match="progress must be"):
        rj.discrete_posterior(mdp, [demo], space, beta=0.5, progress="yes")

    class Bar:
        n = 0

        def update(self, k):
            self.n += k

    bar = Bar()
    rj.discrete_posterior(mdp, [demo], space, beta=0.5, progress=bar)
    assert bar.n > 0
    for ok in (True, False, None, np.bool_(False)):
        assert rj.ExecutionSettings(progress=ok).progress is ok
