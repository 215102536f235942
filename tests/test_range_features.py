"""perception.range_features: label features per range bin and the range-matched distance."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from perception.range_features import (
    RangeFeatures,
    prototype_distance,
    prototype_match,
    range_bins,
)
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


def _match_by_loops(rf, distance, weights, min_pixels, min_labels):
    """prototype_match as plain loops over labels, prototypes and bins."""
    m_l, nb = rf.counts.shape
    out = np.full((m_l, len(weights)), np.nan)
    for j, w in enumerate(weights):
        num = [0.0] * m_l
        den = [0.0] * m_l
        for b in range(nb):
            mem = [i for i in range(m_l) if w[i] > 0 and rf.counts[i, b] >= min_pixels]
            if len(mem) < min_labels:
                continue
            mean = {i: rf.sums[i, b] / rf.counts[i, b] for i in range(m_l) if rf.counts[i, b]}
            p = sum(w[i] * mean[i] for i in mem) / sum(w[i] for i in mem)
            spread = max(float(distance(mean[i], p)) for i in mem)
            if spread <= 0:
                continue
            for m in range(m_l):
                if rf.counts[m, b] >= min_pixels:
                    num[m] += rf.counts[m, b] * float(distance(mean[m], p)) / spread
                    den[m] += rf.counts[m, b]
        for m in range(m_l):
            if den[m] > 0:
                out[m, j] = num[m] / den[m]
    return out


def test_prototype_match_against_loops():
    rng = np.random.default_rng(3)
    m_l, nb, f = 7, 3, 4
    rf = RangeFeatures.empty(m_l, f, (4.0, 8.0))
    rf.counts[:] = rng.choice([0, 20, 60, 300], size=(m_l, nb))
    rf.sums[:] = rng.normal(size=(m_l, nb, f)) * rf.counts[..., None]
    weights = np.zeros((2, m_l))
    weights[0, [0, 1, 2]] = [0.5, 0.3, 0.2]
    weights[1, [3, 4]] = [0.6, 0.4]
    for min_labels in (2, 3):
        got = prototype_match(rf, _euclid, min_pixels=50, min_labels=min_labels)(weights)
        want = _match_by_loops(rf, _euclid, weights, 50, min_labels)
        np.testing.assert_allclose(got, want, rtol=1e-12, equal_nan=True)
        if min_labels == 2:  # the case has both: bins that compare, labels never compared
            assert np.isfinite(got).any() and np.isnan(got).any()


def test_prototype_match_by_hand():
    rf = RangeFeatures.empty(4, 1, (4.0,))
    rf.counts[:] = [[100, 0], [100, 0], [100, 0], [0, 100]]
    rf.sums[:, 0, 0] = [0.0, 200.0, 500.0, 0.0]  # near: members at 0 and 2, a label at 5
    w = np.array([[0.5, 0.5, 0.0, 0.0]])  # prototype 1.0, spread 1.0
    r = prototype_match(rf, _euclid, min_pixels=50, min_labels=2)(w)
    np.testing.assert_allclose(r[:3, 0], [1.0, 1.0, 4.0])
    assert np.isnan(r[3, 0])  # seen only far, where the prototype was never seen
    assert np.isnan(prototype_match(rf, _euclid, min_labels=3)(w)).all()
    with pytest.raises(ValueError, match="min_labels"):
        prototype_match(rf, _euclid, min_labels=1)
    with pytest.raises(ValueError, match="weights"):
        prototype_match(rf, _euclid)(np.ones((1, 3)))


def test_refine_max_match_leaves_a_label_unlike_its_terrain_unknown():
    rf = RangeFeatures.empty(4, 1, (4.0,))
    rf.counts[:] = [[100, 0], [100, 0], [100, 0], [0, 100]]
    rf.sums[:, 0, 0] = [0.0, 200.0, 500.0, 0.0]
    rf.sums[3, 1, 0] = 100.0 * 9.0
    plain = np.array([[0.0], [2.0], [5.0], [9.0]])
    ev = np.array([[5.0], [5.0], [0.0], [0.0]])  # labels 2 and 3 without evidence
    kw = dict(features=plain, min_evidence=1.0, adopt_within=np.inf, distance=_euclid)
    loose = refine_labels(ev, 0.8, **kw)
    assert loose.adopted[2] and loose.adopted[3]
    match = prototype_match(rf, _euclid, min_pixels=50)
    strict = refine_labels(ev, 0.8, prototype_match=match, max_match=2.0, **kw)
    # label 2: 4 spreads from the terrain at its own range: unknown; label 3 was never
    # seen at the terrain's range: not tested, adopted as before
    assert not strict.adopted[2] and strict.remote[2] and strict.assignment[2] == -1
    assert strict.adopted[3] and strict.assignment[3] == 0
    assert 2 in strict.unmapped_labels
    same = refine_labels(ev, 0.8, prototype_match=match, max_match=4.0, **kw)
    np.testing.assert_array_equal(same.assignment, loose.assignment)
    with pytest.raises(ValueError, match="max_match"):
        refine_labels(ev, 0.8, max_match=2.0, **kw)
    with pytest.raises(ValueError, match="max_match"):
        refine_labels(ev, 0.8, prototype_match=match, max_match=0.0, **kw)
