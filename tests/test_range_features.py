"""perception.range_features: label features per range bin and the range-matched distance."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from perception.range_features import RangeFeatures, prototype_distance, range_bins
from perception.refine import refine_labels


def _euclid(a, b):
    return np.sqrt(((a - b) ** 2).sum(axis=-1))


def test_range_bins_by_hand():
    pts = np.zeros((1, 4, 3))
    pts[0, :, 0] = [1.0, 4.0, 5.0, 9.0]
    rays = SimpleNamespace(
        camera=SimpleNamespace(position=np.array([0.0, 0.0, 1.0])),
        points=pts,
        valid=np.array([[True, True, True, False]]),
    )
    np.testing.assert_array_equal(range_bins(rays, (4.0, 8.0)), [[0, 0, 1, -1]])
    with pytest.raises(ValueError, match="increasing"):
        range_bins(rays, (8.0, 4.0))


def test_add_sums_pixel_features_per_label_and_bin():
    rf = RangeFeatures.empty(2, 2, (4.0,))
    labels = np.array([[0, 0, 1], [1, -1, 0]])
    segments = np.array([[0, 0, 1], [1, 1, 2]])
    feats = np.array([[1.0, 0.0], [0.0, 1.0], [2.0, 2.0]])
    bins = np.array([[0, 1, 1], [0, 0, -1]])  # the last pixel is off the ground
    rf.add(labels, segments, feats, bins)
    np.testing.assert_array_equal(rf.counts, [[1, 1], [1, 1]])
    np.testing.assert_array_equal(rf.sums[0], [[1, 0], [1, 0]])
    np.testing.assert_array_equal(rf.sums[1], [[0, 1], [0, 1]])
    np.testing.assert_array_equal(rf.means()[1, 0], [0.0, 1.0])


def _drifting():
    """Terrain A's strong label near (features 0), terrain B's strong labels near (5) and
    far (3: far, every terrain drifts by -2 / +2 towards the middle); the weak label is
    seen only far with features 2.6, i.e. B's far look, though on its plain features (2.2)
    it lies nearer A."""
    rf = RangeFeatures.empty(4, 1, (4.0,))
    rf.counts[:] = [[100, 100], [100, 0], [0, 100], [0, 100]]
    rf.sums[0] = [[0.0 * 100], [2.0 * 100]]  # A: near 0, far 2
    rf.sums[1] = [[5.0 * 100], [0.0]]  # B near
    rf.sums[2] = [[0.0], [3.0 * 100]]  # B far
    rf.sums[3] = [[0.0], [2.6 * 100]]  # weak, far only
    plain = np.array([[1.0], [5.0], [3.0], [2.2]])
    return rf, plain


def test_prototype_distance_compares_at_the_same_range():
    rf, plain = _drifting()
    w = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.5, 0.5, 0.0]])  # prototypes A and B
    d = prototype_distance(rf, _euclid, plain, min_pixels=50)(w)
    np.testing.assert_allclose(d[3], [0.6, 0.4])  # far: A's far 2.0, B's far 3.0
    np.testing.assert_allclose(d[1], [5.0, 0.0])  # near only: A's near 0, B's near 5.0
    # on the plain features: A at 1.0 (1.2 away), B at 4.0 (1.8 away)
    dp = _euclid(plain[:, None, :], (w @ plain)[None])
    np.testing.assert_allclose(dp[3], [1.2, 1.8])


def test_prototype_distance_nearest_bin_and_fallback():
    rf, plain = _drifting()
    rf.counts[2] = 0  # B seen near only: a far label compares with B's near look
    rf.sums[2] = 0
    rf.counts[1] = [100, 0]
    w = np.array([[0.0, 1.0, 0.0, 0.0]])
    d = prototype_distance(rf, _euclid, plain, min_pixels=50)(w)
    np.testing.assert_allclose(d[3], [5.0 - 2.6])
    rf.counts[3] = 0  # no ground pixels: the plain distance
    d = prototype_distance(rf, _euclid, plain, min_pixels=50)(w)
    np.testing.assert_allclose(d[3], [5.0 - 2.2])
    np.testing.assert_allclose(d[2], [5.0 - 3.0])


def test_refine_adopts_by_range_matched_prototypes():
    rf, plain = _drifting()
    # labels 0 (A) and 1, 2 (B) strong; label 3 weak, no evidence
    ev = np.array([[10.0, 0.0], [0.0, 6.0], [0.0, 4.0], [0.0, 0.0]])
    kw = dict(features=plain, min_evidence=1.0, adopt_within=np.inf, distance=_euclid)
    plain_ref = refine_labels(ev, 0.8, **kw)
    ranged = refine_labels(ev, 0.8, prototype_distance=prototype_distance(rf, _euclid, plain),
                           **kw)  # fmt: skip
    assert plain_ref.adopted[3] and ranged.adopted[3]
    # the plain prototypes: A 1.0, B 0.6 * 5 + 0.4 * 3 = 4.2: label 3 (2.2) is nearer A
    assert plain_ref.assignment[3] == 0
    assert ranged.assignment[3] == 1
    # without prototype_distance nothing changes
    np.testing.assert_array_equal(refine_labels(ev, 0.8, **kw).assignment, plain_ref.assignment)
