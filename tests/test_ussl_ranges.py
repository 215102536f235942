"""Tests of USSL compared at the ranges things were seen at (perception/ussl/ranges.py)."""

from __future__ import annotations

import numpy as np
import pytest

from perception.ussl import ColourTextureFeatures, USSLConfig, cluster_components
from perception.ussl.model import StreamFitter
from perception.ussl.ranges import (
    allowed_at_range,
    fold_targets,
    group_ranges,
    range_matched,
    range_sums,
    superpixel_bins,
)
from perception.ussl.superpixels import frame_superpixels


def _euclid(a, b):
    return np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1))


def test_range_matched_against_a_loop():
    rng = np.random.default_rng(0)
    n, k, nb, f = 5, 4, 3, 2
    m, c = rng.normal(size=(n, nb, f)), rng.integers(0, 120, size=(n, nb)).astype(float)
    m2, c2 = rng.normal(size=(k, nb, f)), rng.integers(0, 120, size=(k, nb)).astype(float)
    c[0] = [100, 0, 0]
    c2[0] = [0, 0, 100]  # drive 0 and other 0 share no bin
    d = range_matched(m, c, _euclid, 50, others=(m2, c2))
    for p in range(n):
        for q in range(k):
            num = den = 0.0
            for b in range(nb):
                if c[p, b] >= 50 and c2[q, b] >= 50:
                    w = min(c[p, b], c2[q, b])
                    num += w * np.linalg.norm(m[p, b] - m2[q, b])
                    den += w
            want = num / den if den > 0 else np.inf
            assert d[p, q] == pytest.approx(want) if np.isfinite(want) else np.isinf(d[p, q])
    assert np.isinf(d[0, 0])


def test_range_matched_rejects_bad_shapes():
    with pytest.raises(ValueError, match="must match"):
        range_matched(np.zeros((2, 3, 4)), np.zeros((2, 2)), _euclid)
    with pytest.raises(ValueError, match="differ"):
        range_matched(np.zeros((2, 3, 4)), np.zeros((2, 3)), _euclid,
                      others=(np.zeros((1, 2, 4)), np.zeros((1, 2))))  # fmt: skip


def test_range_sums_and_group_ranges_against_pixels():
    rng = np.random.default_rng(1)
    img = (rng.random((24, 32, 3)) * 255).astype(np.uint8)
    ext = ColourTextureFeatures()
    frames = [frame_superpixels(img, ext, 12, 10.0), frame_superpixels(img[::-1], ext, 12, 10.0)]
    offs = np.cumsum([0] + [fr.n for fr in frames])
    node_model = rng.integers(0, 3, size=offs[-1])
    bins = np.repeat(np.arange(3), 8)[:, None].repeat(32, axis=1)  # rows 0-7, 8-15, 16-23
    sums, cnt = range_sums(frames, node_model, offs, bins, 3, 3)
    want_s, want_c = np.zeros_like(sums), np.zeros_like(cnt)
    for i, fr in enumerate(frames):
        model = node_model[offs[i] : offs[i + 1]][fr.segments]
        for m in range(3):
            for b in range(3):
                sel = (model == m) & (bins == b)
                want_c[m, b] += sel.sum()
                want_s[m, b] += fr.features[fr.segments[sel]].sum(axis=0)
    np.testing.assert_allclose(sums, want_s)
    np.testing.assert_array_equal(cnt, want_c)
    means, gc = group_ranges((sums, cnt), np.array([0, 0, 1]), 2)
    np.testing.assert_array_equal(gc, [cnt[0] + cnt[1], cnt[2]])
    np.testing.assert_allclose(means[0, 0], (sums[0, 0] + sums[1, 0]) / gc[0, 0])
    with pytest.raises(ValueError, match="by_range"):
        group_ranges((sums, cnt), np.array([0, 1]), 2)


def test_superpixel_bins_and_allowed_labels():
    seg = np.array([[0, 0, 1], [0, 1, 1], [2, 2, 2]])
    bins = np.array([[1, 1, 1], [0, 0, 0], [0, 0, 1]])
    np.testing.assert_array_equal(superpixel_bins(seg, bins, 3, 2), [1, 0, 0])
    counts = np.array([[100, 0], [0, 100], [10, 10]])  # label 0 near only, 1 far only
    ok = allowed_at_range(np.array([0, 1]), counts, 50)
    np.testing.assert_array_equal(ok, [[True, False, False], [False, True, False]])
    # a range no label was seen at: any label
    assert allowed_at_range(np.array([1]), np.array([[100, 0]]), 50).all()
    with pytest.raises(ValueError, match="range bins"):
        superpixel_bins(seg, bins[:2], 3, 2)


def _components(rng, centres, ranges, per=6):
    """Local models around ``centres`` (one component each), seen at ``ranges`` (bins)."""
    feats, comp, sums, cnt = [], [], [], []
    for c, (mu, rb) in enumerate(zip(centres, ranges, strict=True)):
        for _ in range(per):
            x = np.asarray(mu, float) + 0.05 * rng.normal(size=2)
            feats.append(x)
            comp.append(c)
            n = np.zeros(3)
            n[list(rb)] = 100.0
            cnt.append(n)
            sums.append(n[:, None] * x[None])
    return np.array(feats), np.array(comp), (np.array(sums), np.array(cnt))


def test_cluster_components_by_range_keeps_unseen_ranges_apart():
    rng = np.random.default_rng(2)
    centres = [(0, 0), (0.1, 0), (0.05, 0.1), (5, 5), (5.1, 5), (5, 5.1)]
    same = [(0, 1, 2)] * 6
    f, comp, by = _components(rng, centres, same)
    w = np.ones(len(f))
    plain = cluster_components(f, w, comp, 3.0)
    # every component seen at every range with its own look: the same groups as without
    np.testing.assert_array_equal(cluster_components(f, w, comp, 3.0, by_range=by), plain)
    assert len(np.unique(plain)) == 2
    # the first blob's third component seen only far, the others only near: kept apart
    f, comp, by = _components(rng, centres, [(0,), (0,), (2,), (0, 1), (0, 1), (0, 1)])
    g = cluster_components(f, w, comp, 3.0, by_range=by)
    assert len(np.unique(g)) == 3
    assert len(np.unique(g[comp == 2])) == 1 and g[comp == 2][0] not in g[comp < 2]
    assert len(np.unique(g[comp < 2])) == 1
    # without the gate, components never seen at one range compare on their prototypes
    open_ = cluster_components(f, w, comp, 3.0, by_range=by, range_gate=False)
    assert len(np.unique(open_)) == 2 and len(np.unique(open_[comp < 3])) == 1


def test_fold_targets_prefer_the_nearest_comparable():
    feat = np.array([[0.0, 0.0], [1.0, 0.0], [0.1, 0.0]])
    big = np.array([True, True, False])
    comp = np.arange(3)
    cnt = np.array([[100.0, 0.0], [0.0, 100.0], [0.0, 100.0]])  # 2 is seen far, as 1
    by = (cnt[:, :, None] * feat[:, None, :], cnt)
    plain = np.array([0, 1, 0])
    ext = ColourTextureFeatures()
    np.testing.assert_array_equal(fold_targets(ext, feat, big, comp, None, plain), plain)
    np.testing.assert_array_equal(fold_targets(ext, feat, big, comp, by, plain), [0, 1, 1])
    # without the gate, 2 may fold into 0, which it was never seen at the range of
    cnt[1] = [100.0, 100.0]
    by = (cnt[:, :, None] * feat[:, None, :], cnt)
    np.testing.assert_array_equal(fold_targets(ext, feat, big, comp, by, plain), [0, 1, 1])
    got = fold_targets(ext, feat, big, comp, by, plain, gate=False)
    np.testing.assert_array_equal(got, [0, 1, 0])


def _stream(n=8, h=40, w=56):
    rng = np.random.default_rng(3)
    frames = []
    for t in range(n):
        img = np.empty((h, w, 3))
        img[: h // 2] = [0.3, 0.6, 0.2]
        img[h // 2 :] = [0.6, 0.55, 0.5]
        img[:, : w // 3 + t % 3] *= 0.7
        img = img * (0.8 + 0.4 * rng.random((h, w, 1)))
        frames.append((np.clip(img, 0, 1) * 255).astype(np.uint8))
    return frames


def test_stream_fitter_with_one_range_bin_is_the_plain_fit():
    frames = _stream()
    cfg = USSLConfig(n_segments=30, window=4, cluster_z=3.0)
    models = []
    for bins in (None, np.zeros((40, 56), dtype=np.int64)):
        fit = StreamFitter(cfg, ColourTextureFeatures(), bins=bins)
        for img in frames:
            fit.add_image(img)
        models.append(fit.finish())
    (m0, l0, g0), (m1, l1, g1) = models
    assert l0.range_counts is None and m0.range_counts is None
    np.testing.assert_array_equal(g0.label_of_model, g1.label_of_model)
    np.testing.assert_allclose(m0.features, m1.features)
    np.testing.assert_array_equal(l1.range_counts.sum(axis=1), l1.sizes)
    np.testing.assert_array_equal(m1.range_counts[:, 0], m1.sizes)
    for img in frames[:2]:
        np.testing.assert_array_equal(m0.classify(img), m1.classify(img))


def test_stream_fitter_rejects_bad_bins():
    with pytest.raises(ValueError, match="bins"):
        StreamFitter(USSLConfig(), ColourTextureFeatures(), bins=-np.ones((4, 4), dtype=int))
    fit = StreamFitter(USSLConfig(n_segments=30, window=2), ColourTextureFeatures(),
                       bins=np.zeros((8, 8), dtype=int))  # fmt: skip
    frames = _stream(n=2)
    fit.add_image(frames[0])
    with pytest.raises(ValueError, match="range bins"):
        fit.add_image(frames[1])


def test_range_steps_choose_what_compares_at_each_range():
    frames = _stream()
    bins = np.zeros((40, 56), dtype=np.int64)
    bins[:20] = 1
    cfg = USSLConfig(n_segments=30, window=4, cluster_z=3.0, range_steps=["cluster"])
    assert cfg.range_steps == ("cluster",)
    fit = StreamFitter(cfg, ColourTextureFeatures(), bins=bins)
    for img in frames:
        fit.add_image(img)
    model, _, _ = fit.finish()
    sp = frame_superpixels(frames[0], model.extractor, 30, 10.0)
    assert model.allowed(sp) is None  # "classify" not among the steps
    full = USSLConfig(n_segments=30, window=4, cluster_z=3.0)
    from dataclasses import replace

    ok = replace(model, config=full).allowed(sp)
    assert ok.shape == (sp.n, model.n_labels) and ok.any(axis=1).all()
    with pytest.raises(ValueError, match="range_steps"):
        USSLConfig(range_steps=("cluster", "merge"))
