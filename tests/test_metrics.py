"""Metrics on hand-made paths (§7, (3.15), (4.13))."""

import math

import numpy as np
import pytest

from rabrl_jax.nav.metrics import modified_hausdorff, path_length, risk, welch_test


def test_risk_fraction_of_states():
    f = np.zeros((3, 4, 2))
    f[..., 0] = 1.0
    f[1, 1:3] = [0.0, 1.0]
    path = [(0, 0), (1, 1), (1, 2), (2, 3)]
    assert risk(path, f, 1) == pytest.approx(0.5)
    assert risk(path, f, 0) == pytest.approx(0.5)
    f[1, 1] = [0.6, 0.4]
    assert risk(path, f, 1) == pytest.approx(1.4 / 4)
    assert risk(path, f, 1, threshold=0.5) == pytest.approx(0.25)
    with pytest.raises(ValueError, match="out of range"):
        risk(path, f, 2)
    with pytest.raises(ValueError, match="leaves"):
        risk([(0, 0), (3, 0)], f, 0)
    with pytest.raises(ValueError, match="\\[T, 2\\]"):
        risk(np.zeros((3, 3)), f, 0)


def test_path_length_metres():
    path = [(0, 0), (0, 1), (1, 2), (2, 2)]
    assert path_length(path, 0.5) == pytest.approx(0.5 * (2 + math.sqrt(2)))
    assert path_length([(3, 3)], 1.0) == 0.0
    with pytest.raises(ValueError, match="positive"):
        path_length(path, 0.0)


def test_welch_matches_scipy():
    from scipy import stats  # here, not at import: about 1 s of every worker's collection

    a = [0.1, 0.3, 0.2, 0.5, 0.4]
    b = [0.6, 0.9, 0.7, 0.8, 1.2]
    res = welch_test(a, b)
    ref = stats.ttest_ind(a, b, equal_var=False)
    assert res.pvalue == pytest.approx(ref.pvalue)
    assert res.statistic == pytest.approx(ref.statistic)
    assert res.mean_a == pytest.approx(0.3) and res.mean_b == pytest.approx(0.84)


def test_welch_zero_variance():
    assert welch_test([0, 0, 0], [0, 0, 0]).pvalue == 1.0
    r = welch_test([0, 0, 0], [0.5, 0.5, 0.5])
    assert r.pvalue == 0.0 and r.statistic == -math.inf
    r = welch_test([0, 0, 0, 0], [0.5, 0.4, 0.6, 0.5])  # one constant sample: scipy decides
    assert 0.0 < r.pvalue < 0.01
    with pytest.raises(ValueError, match="at least 2"):
        welch_test([1.0], [1.0, 2.0])
    with pytest.raises(ValueError, match="NaN"):
        welch_test([1.0, np.nan], [1.0, 2.0])


def test_modified_hausdorff():
    a = [(0, 0), (0, 1), (0, 2)]
    b = [(1, 0), (1, 1), (1, 2)]
    assert modified_hausdorff(a, b) == pytest.approx(1.0)
    assert modified_hausdorff(a, a) == 0.0
    # directed: from A to B
    c = [(0, 0)]
    assert modified_hausdorff(c, a, resolution=0.5) == 0.0
    assert modified_hausdorff(a, c, resolution=0.5) == pytest.approx(0.5 * (0 + 1 + 2) / 3)
    with pytest.raises(ValueError, match="expert"):
        modified_hausdorff(np.zeros((0, 2)), a)


def test_risk_feature_threshold_and_resolutions_are_checked():
    # risk(..., 2.7) was feature 2, True feature 1, 'mud' int()'s error, threshold=nan a risk
    # of 0; a GridMDP as the features raised float()'s TypeError; modified_hausdorff with
    # resolution -1 gave -1.0 m and NaN a NaN
    import rabrl_jax as rj

    feat = np.eye(3)[np.array([[0, 1, 2], [2, 1, 0]])]
    path = [(0, 0), (0, 1), (0, 2)]
    assert risk(path, rj.GridMDP(feat), 2) == risk(path, feat, np.int64(2)) == pytest.approx(1 / 3)
    for bad in (2.7, True, "mud"):
        with pytest.raises(ValueError, match="feature must be an integer index in 0..2"):
            risk(path, feat, bad)
    with pytest.raises(ValueError, match="threshold must be a finite number"):
        risk(path, feat, 2, threshold=float("nan"))
    for bad in (-1.0, float("nan"), float("inf"), 0.0):
        with pytest.raises(ValueError, match="resolution must be a positive number of metres"):
            modified_hausdorff([(0, 0)], [(1, 0)], resolution=bad)
        with pytest.raises(ValueError, match="resolution must be a positive number of metres"):
            path_length(path, resolution=bad)


def test_a_demonstration_is_a_path():
    # a Demonstration (a demo, simulate_demonstration's draw) was "path must have shape
    # [T, 2] with T >= 1, got ()"
    import rabrl_jax as rj

    cells = [(0, 0), (0, 1), (1, 2)]
    demo = rj.Demonstration(cells)
    feat = np.eye(3)[np.array([[0, 1, 2], [2, 1, 0]])]
    assert path_length(demo, 0.5) == path_length(cells, 0.5)
    assert risk(demo, feat, 2) == risk(cells, feat, 2)
    assert modified_hausdorff(demo, demo) == 0.0
