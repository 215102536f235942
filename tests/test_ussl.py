"""Tests of the unsupervised scene labeler (§9.5, (4.14)-(4.19))."""

from __future__ import annotations

import numpy as np
import pytest
from skimage import data

from perception.ussl import (
    BlockFeatures,
    ColourTextureFeatures,
    FeatureExtractor,
    USSLConfig,
    agglomerate,
    chi_square,
    fit_stream,
    frame_superpixels,
    global_labels,
    prune_edges,
    rag_edges,
    similarity,
    temporal_edges,
    window_starts,
)
from perception.ussl.features import _soft_hist


def _two_texture_stream(n_frames: int = 6, h: int = 48, w: int = 64) -> tuple[list, np.ndarray]:
    """Frames with green grass on the left and grey gravel on the right; the border moves."""
    grass = data.grass()[::4, ::4].astype(float) / 255.0
    gravel = data.gravel()[::4, ::4].astype(float) / 255.0
    frames, truth = [], []
    for t in range(n_frames):
        border = w // 2 + (t % 3) - 1
        g = grass[t : t + h, t : t + w]
        v = gravel[t : t + h, t : t + w]
        img = np.empty((h, w, 3))
        img[:, :border] = np.array([0.25, 0.55, 0.15]) * (0.7 + 0.6 * g[:, :border, None])
        img[:, border:] = np.array([0.55, 0.52, 0.48]) * (0.7 + 0.6 * v[:, border:, None])
        frames.append((np.clip(img, 0, 1) * 255).astype(np.uint8))
        gt = np.zeros((h, w), dtype=np.int64)
        gt[:, border:] = 1
        truth.append(gt)
    return frames, np.stack(truth)


def test_two_textures_found():
    frames, truth = _two_texture_stream()
    res = fit_stream(frames, USSLConfig(n_segments=40, window=4))
    assert res.labels.shape == truth.shape
    assert 2 <= res.n_labels <= 4
    left = np.bincount(res.labels[truth == 0], minlength=res.n_labels)
    right = np.bincount(res.labels[truth == 1], minlength=res.n_labels)
    assert left.argmax() != right.argmax()
    assert left.max() / left.sum() > 0.9 and right.max() / right.sum() > 0.9
    assert res.frames_per_second > 0
    # a new frame is classified with the same labels
    new = res.model.classify(frames[0])
    assert np.mean(new == res.labels[0]) > 0.95


def test_agglomerate_two_groups_learned_threshold():
    # a chain of 10 nodes: two tight groups of 5 with a large jump in between
    rng = np.random.default_rng(0)
    f = np.concatenate([rng.normal(0, 0.01, (5, 2)), rng.normal(3, 0.01, (5, 2))])
    edges = np.stack([np.arange(9), np.arange(1, 10)], axis=1)
    labels, thr = agglomerate(f, np.ones(10), edges)
    assert np.all(labels[:5] == labels[0]) and np.all(labels[5:] == labels[5])
    assert labels[0] != labels[5]
    assert np.all(np.isfinite(thr))
    # isolated nodes stay alone
    lab2, thr2 = agglomerate(f, np.ones(10), np.zeros((0, 2), int))
    assert np.array_equal(lab2, np.arange(10)) and np.all(np.isnan(thr2))


def test_similarity_and_edges():
    assert similarity(np.zeros(3), np.zeros(3)) == 1.0
    assert similarity(np.zeros(2), np.array([3.0, 4.0])) == pytest.approx(1 / 6)
    seg = np.array([[0, 0, 1], [2, 2, 1]])
    assert rag_edges(seg).tolist() == [[0, 1], [0, 2], [1, 2]]
    a = np.array([[0, 0, 1, 1]])
    b = np.array([[0, 1, 1, 1]])
    assert temporal_edges(a, b).tolist() == [[0, 0], [1, 1]]


def test_window_starts():
    assert window_starts(3, 6).tolist() == [0]
    assert window_starts(12, 6).tolist() == [0, 3, 6]
    assert window_starts(13, 6).tolist() == [0, 3, 6, 7]
    with pytest.raises(ValueError, match="even"):
        window_starts(10, 5)


def test_global_graph_pruning_hand_made():
    # windows: 0 -> models 0, 1, 2 ; 1 -> models 3, 4. Model 2 is small and straddles.
    group = np.array([0, 0, 0, 1, 1])
    edges = np.array([[0, 3], [1, 4], [2, 3], [2, 4], [0, 4]])
    weights = np.array([100.0, 90.0, 5.0, 5.0, 2.0])
    kept = prune_edges(edges, weights, 5, 0.1, group)
    # (2, 3): share 0.5 at 2 but 5/105 < 0.1 at 3; (0, 4): 2/102 at 0
    assert kept.tolist() == [True, True, False, False, False]
    labels, kept2 = global_labels(edges, weights, 5, 0.1, group)
    assert np.array_equal(kept, kept2)
    assert labels[0] == labels[3] and labels[1] == labels[4]
    assert labels[0] != labels[1] and labels[2] not in (labels[0], labels[1])
    # delta = 0 keeps every edge: everything is one component
    labels0, _ = global_labels(edges, weights, 5, 0.0, group)
    assert len(np.unique(labels0)) == 1
    with pytest.raises(ValueError, match="delta"):
        prune_edges(edges, weights, 5, 1.5)
    with pytest.raises(ValueError, match="weights"):
        prune_edges(edges, weights[:2], 5, 0.1)


def test_feature_extractor_interface_and_errors():
    frames, _ = _two_texture_stream(1)
    ext = ColourTextureFeatures()
    assert isinstance(ext, FeatureExtractor)
    sp = frame_superpixels(frames[0], ext, n_segments=20)
    assert sp.features.shape == (sp.n, ext.dim)
    assert sp.sizes.sum() == frames[0].shape[0] * frames[0].shape[1]

    class MeanRGB:
        dim = 3

        def __call__(self, image, segments, n):
            s = segments.ravel()
            cnt = np.bincount(s, minlength=n)
            return (
                np.stack([np.bincount(s, image[..., c].ravel(), n) / cnt for c in range(3)], 1)
                / 255.0
            )

    res = fit_stream(frames * 2, USSLConfig(n_segments=20, window=2), extractor=MeanRGB())
    assert res.n_labels >= 1
    with pytest.raises(ValueError, match="uint8"):
        frame_superpixels(frames[0].astype(float))
    with pytest.raises(ValueError, match="empty"):
        fit_stream([])
    with pytest.raises(ValueError, match="window"):
        USSLConfig(window=3)


def test_chi_square_against_a_loop():
    rng = np.random.default_rng(1)
    p, q = rng.random((4, 7)), rng.random((4, 7))
    p[0, 2] = q[0, 2] = 0.0  # a bin empty in both counts 0
    p /= p.sum(1, keepdims=True)
    q /= q.sum(1, keepdims=True)
    ref = [
        0.5 * sum((a - b) ** 2 / (a + b) for a, b in zip(x, y, strict=True) if a + b > 0)
        for x, y in zip(p, q, strict=True)
    ]
    np.testing.assert_allclose(chi_square(p, q), ref, rtol=1e-12)
    np.testing.assert_allclose(chi_square(p[:, None], q[None]).diagonal(), ref, rtol=1e-12)
    assert chi_square(p[1], p[1]) == 0.0 and chi_square([1.0, 0.0], [0.0, 1.0]) == 1.0


def test_soft_histogram_against_a_loop():
    seg = np.array([[0, 0, 1], [1, 1, 0]])
    x = np.array([[0.5, 1.0, 3.9], [2.25, 0.1, 1.5]])  # in bin units, 4 bins
    h = _soft_hist(seg, x, 2, 4)
    ref = np.zeros((2, 4))
    for s, v in zip(seg.ravel(), x.ravel(), strict=True):
        c = min(max(v - 0.5, 0.0), 3.0)
        lo = int(np.floor(c))
        hi = min(lo + 1, 3)
        ref[s, lo] += 1 - (c - lo)
        ref[s, hi] += c - lo
    ref /= ref.sum(1, keepdims=True)
    np.testing.assert_allclose(h, ref)
    np.testing.assert_allclose(h[0], [0.5, 0.5, 0.0, 0.0])  # 0.5, 1.0 and 1.5 bin units


def test_block_features_and_distance_against_a_loop():
    frames, _ = _two_texture_stream(1)
    sp = frame_superpixels(frames[0], BlockFeatures(), 20, 10.0)
    ext = BlockFeatures()
    f = sp.features
    assert f.shape == (sp.n, ext.dim) and ext.dim == 3 + 3 * 16 + 2 * 10
    nb, p2 = 16, 10
    for k in range(3):
        np.testing.assert_allclose(f[:, 3 + k * nb : 3 + (k + 1) * nb].sum(1), 1.0)
    d = ext.distance(f[:, None], f[None])
    assert d.shape == (sp.n, sp.n) and np.all((d >= 0) & (d <= 1))
    np.testing.assert_allclose(np.diagonal(d), 0.0, atol=1e-15)
    for i, j in ((0, 1), (2, sp.n - 1)):
        a, b = f[i], f[j]
        d_mean = 1 - np.exp(-np.linalg.norm(a[:3] - b[:3]) / ext.colour_scale)
        d_col = np.mean(
            [
                chi_square(a[3 + k * nb : 3 + (k + 1) * nb], b[3 + k * nb : 3 + (k + 1) * nb])
                for k in range(3)
            ]
        )
        o = 3 + 3 * nb
        d_tex = np.mean(
            [
                chi_square(a[o + k * p2 : o + (k + 1) * p2], b[o + k * p2 : o + (k + 1) * p2])
                for k in range(2)
            ]
        )
        assert d[i, j] == pytest.approx((d_mean + d_col + d_tex) / 3, rel=1e-12)  # fmt: skip
    with pytest.raises(ValueError, match="lbp_radii"):
        BlockFeatures(lbp_radii=())


def test_history_rule_a_tight_cluster_refuses_what_the_looser_rule_takes():
    # a tight pair (0, 0.01) and a far node 0.3 on a chain: s = 0.990 inside, 0.772 across
    f = np.array([[0.0], [0.01], [0.3]])
    edges = np.array([[0, 1], [1, 2]])
    loose, _ = agglomerate(f, np.ones(3), edges, slack=0.1)
    assert loose.tolist() == [0, 0, 0]  # min(0.990, 0.775) - 0.1 <= 0.772: the far node leaks in
    strict, thr = agglomerate(f, np.ones(3), edges, rule="history")
    assert strict.tolist() == [0, 0, 1]  # 0.772 is far below the pair's history (0.990, sd 0)
    assert thr[0] == pytest.approx(1 / 1.01)
    # without a tight side the history test merges: two loose nodes, s = 1/1.2 both ways
    two, _ = agglomerate(np.array([[0.0], [0.2]]), np.ones(2), edges[:1], rule="history")
    assert two.tolist() == [0, 0]
    with pytest.raises(ValueError, match="rule"):
        agglomerate(f, np.ones(3), edges, rule="mean")


def test_majority_support_one_mixed_local_model_does_not_fuse_two_labels():
    # window 0: paving 0, gravel 1; window 1: model 2 mixes both; window 2: paving 3,
    # gravel 4 (windows 0 and 2 do not overlap)
    group = np.array([0, 0, 1, 2, 2])
    edges = np.array([[0, 2], [1, 2], [2, 3], [2, 4]])
    weights = np.array([490.0, 450.0, 500.0, 460.0])
    fused, _ = global_labels(edges, weights, 5, 0.1, group)
    assert len(np.unique(fused)) == 1  # the source's rule: one label for both terrains
    lab, kept = global_labels(edges, weights, 5, 0.1, group, majority=True)
    assert kept.tolist() == [True, False, True, False]
    assert lab[0] == lab[2] == lab[3]
    assert lab[1] != lab[0] and lab[4] != lab[0] and lab[1] != lab[4]
    # an edge must hold the majority at both ends: (1, 2) is all of 1's, a third of 2's
    g2 = np.array([0, 0, 1, 1])
    e2 = np.array([[0, 2], [0, 3], [1, 2]])
    w2 = np.array([60.0, 40.0, 30.0])
    assert prune_edges(e2, w2, 4, 0.1, g2).tolist() == [True, True, True]
    assert prune_edges(e2, w2, 4, 0.1, g2, majority=True).tolist() == [True, False, False]


@pytest.mark.parametrize("budget", [1, 7, 1 << 17])
@pytest.mark.parametrize("blocks", [False, True])
def test_nearest_against_a_loop_in_any_block_size(budget, blocks):
    """nearest() in row blocks sized by its memory budget (one row at a time up to all rows
    at once) picks what a plain loop over points and centres picks."""
    from perception.ussl import nearest

    rng = np.random.default_rng(3)
    ext = BlockFeatures() if blocks else ColourTextureFeatures()
    x = rng.random((23, ext.dim))
    c = rng.random((5, ext.dim))
    want = []
    for p in x:
        if blocks:
            d = [float(ext.distance(p, q)) for q in c]
        else:
            d = [sum((pi - qi) ** 2 for pi, qi in zip(p, q, strict=True)) for q in c]
        want.append(int(np.argmin(d)))
    np.testing.assert_array_equal(nearest(ext, x, c, budget=budget), want)
    # allowed: each row among its own centres only
    ok = rng.random((23, 5)) < 0.5
    ok[np.arange(23), rng.integers(0, 5, 23)] = True
    want = []
    for p, a in zip(x, ok, strict=True):
        d = [float(ext.distance(p, q)) if blocks else float(((p - q) ** 2).sum()) for q in c]
        want.append(min((d[m], m) for m in range(5) if a[m])[1])
    np.testing.assert_array_equal(nearest(ext, x, c, budget=budget, allowed=ok), want)
    with pytest.raises(ValueError, match="no centres"):
        nearest(ext, x, c[:0])


def _merge_labels_loop(f, w, g, z, dist):
    """Plain-loop reference of merge_labels: prototypes, member spreads, the best pair."""
    g = list(np.unique(g, return_inverse=True)[1])
    while True:
        labs = sorted(set(g))
        proto, lim = {}, {}
        for c in labs:
            idx = [i for i in range(len(g)) if g[i] == c]
            tw = sum(w[i] for i in idx)
            proto[c] = sum(w[i] * f[i] for i in idx) / tw
            ds = [float(dist(f[i], proto[c])) for i in idx]
            m = sum(w[i] * d for i, d in zip(idx, ds, strict=True)) / tw
            v = sum(w[i] * (d - m) ** 2 for i, d in zip(idx, ds, strict=True)) / tw
            lim[c] = m + z * np.sqrt(v)
        best = None
        for a in labs:
            for b in labs:
                if a < b:
                    d = float(dist(proto[a], proto[b]))
                    if d <= lim[a] and d <= lim[b] and (best is None or d < best[0]):
                        best = (d, a, b)
        if best is None:
            return np.unique(g, return_inverse=True)[1]
        g = [best[1] if c == best[2] else c for c in g]


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("scaled", [False, True])
def test_merge_labels_against_a_loop(seed, scaled):
    """Blobs split into several labels: merge_labels joins what the plain loop joins."""
    from perception.ussl import BlockScaled
    from perception.ussl.labels import merge_labels

    rng = np.random.default_rng(seed)
    centres = np.array([[0.0, 0.0, 0.0, 0.0], [3.0, 0.0, 1.0, 0.0], [0.0, 4.0, 0.0, 2.0]])
    blob = rng.integers(0, 3, 60)
    f = centres[blob] + rng.normal(0, 0.5, (60, 4))
    w = rng.integers(1, 50, 60).astype(float)
    g = blob * 2 + rng.integers(0, 2, 60)  # each blob cut in two labels
    ext = BlockScaled(ColourTextureFeatures(), ((0, 1), (1, 4)), (0.5, 2.0)) if scaled else None
    dist = ext.distance if scaled else (lambda a, b: np.sqrt(((a - b) ** 2).sum(-1)))
    for z in (0.0, 1.0, 2.0):
        got = merge_labels(f, w, g, z, ext.distance if scaled else None)
        np.testing.assert_array_equal(got, _merge_labels_loop(f, w, g, z, dist))
    assert len(np.unique(merge_labels(f, w, g, 2.0, dist))) < len(np.unique(g))
    with pytest.raises(ValueError, match="sizes"):
        merge_labels(f, -w, g)


def test_block_variances_and_block_scaled_distance_against_loops():
    from perception.ussl import BlockScaled
    from perception.ussl.labels import block_variances

    rng = np.random.default_rng(5)
    ext = ColourTextureFeatures()
    blocks = ext.blocks()
    assert blocks[0] == (0, 3) and blocks[-1][1] == ext.dim and len(blocks) == 5
    f = rng.random((30, ext.dim))
    w = rng.integers(1, 9, 30).astype(float)
    g = rng.integers(0, 4, 30)
    v = block_variances(f, w, g, blocks)
    for b, (lo, hi) in enumerate(blocks):
        num = 0.0
        for i in range(30):
            members = [k for k in range(30) if g[k] == g[i]]
            mu = sum(w[k] * f[k, lo:hi] for k in members) / sum(w[k] for k in members)
            num += w[i] * sum((f[i, c] - mu[c - lo]) ** 2 for c in range(lo, hi))
        assert v[b] == pytest.approx(num / w.sum())
    s = BlockScaled(ext, blocks, tuple(v))
    x, y = f[0], f[1]
    want = np.sqrt(
        sum(
            sum((x[c] - y[c]) ** 2 for c in range(lo, hi)) / v[b]
            for b, (lo, hi) in enumerate(blocks)
        )
        / len(blocks)
    )
    assert float(s.distance(x, y)) == pytest.approx(want)
    assert s.distance(f[:, None], f[None]).shape == (30, 30) and s.dim == ext.dim
    with pytest.raises(ValueError, match="variances"):
        BlockScaled(ext, blocks, (1.0, 0.0, 1.0, 1.0, 1.0))


def test_fine_band_cuts_its_rows_into_smaller_connected_superpixels():
    frames, _ = _two_texture_stream(1, h=48, w=64)
    img = frames[0]
    plain = frame_superpixels(img, ColourTextureFeatures(), 20)
    sp = frame_superpixels(img, ColourTextureFeatures(), 20, fine_rows=(8, 20), fine_factor=4.0)
    seg = sp.segments
    n = sp.n
    assert np.array_equal(np.unique(seg), np.arange(n)) and sp.features.shape[0] == n
    inside = np.zeros(seg.shape, dtype=bool)
    inside[8:20] = True
    # no superpixel crosses the band's edges, and every superpixel is one connected piece
    from scipy import ndimage

    for k in range(n):
        m = seg == k
        assert inside[m].all() or not inside[m].any()
        assert ndimage.label(m)[1] == 1
    band = np.unique(seg[inside])
    assert band.size > np.unique(plain.segments[inside]).size
    assert sp.sizes[band].mean() < 0.5 * np.delete(sp.sizes, band).mean()
    # an empty or one-row band is one SLIC over the frame
    same = frame_superpixels(img, ColourTextureFeatures(), 20, fine_rows=(5, 6))
    np.testing.assert_array_equal(same.segments, plain.segments)
    with pytest.raises(ValueError, match="fine_factor"):
        frame_superpixels(img, None, 20, fine_rows=(8, 20), fine_factor=0.5)
    with pytest.raises(ValueError, match="fine_rows"):
        USSLConfig(fine_rows=(10, 4))


def test_model_labels_the_band_among_the_labels_around_each_piece_against_a_loop():
    from dataclasses import replace

    from perception.ussl import frame_superpixel_pair

    frames, _ = _two_texture_stream(6, h=48, w=64)
    res = fit_stream(frames, USSLConfig(n_segments=20, window=4, features="invariant"))
    model = res.model
    for flat in (1.0, 4.0):
        cfg = replace(model.config, fine_rows=(8, 20), fine_factor=2.0, fine_flat=flat)
        fine = replace(model, config=cfg)
        img = frames[3]
        got = fine.classify(img)
        plain, cut = frame_superpixel_pair(img, model.extractor, 20, 10.0, (8, 20), 2.0, True, flat)
        coarse = model.classify_features(plain.features)
        want = coarse[plain.segments]
        adj = {(int(a), int(b)) for a, b in plain.edges} | {
            (int(b), int(a)) for a, b in plain.edges
        }
        for k in np.unique(cut.segments[8:20]):
            under = set(np.unique(plain.segments[cut.segments == k]).tolist())
            around = under | {b for a, b in adj if a in under}
            cand = sorted({int(coarse[c]) for c in around})
            d = [float(model.extractor.distance(cut.features[k], model.features[m])) for m in cand]
            want[cut.segments == k] = cand[int(np.argmin(d))]
        np.testing.assert_array_equal(got, want)
        assert not np.array_equal(cut.segments[8:20], plain.segments[8:20])


def test_label_frame_is_classify_with_its_superpixels():
    """label_frame gives classify's labels and the superpixels (the band's finer ones with
    fine_rows) whose features labelled every pixel."""
    from dataclasses import replace

    from perception.ussl import frame_superpixel_pair

    frames, _ = _two_texture_stream(6, h=48, w=64)
    model = fit_stream(frames, USSLConfig(n_segments=20, window=4, features="invariant")).model
    img = frames[2]
    for rows in (None, (8, 20)):
        m = replace(model, config=replace(model.config, fine_rows=rows))
        lab, seg, feats = m.label_frame(img)
        np.testing.assert_array_equal(lab, m.classify(img))
        plain, fine = frame_superpixel_pair(
            img, model.extractor, 20, 10.0, rows, m.config.fine_factor, True, m.config.fine_flat
        )
        want = plain if fine is None else fine
        np.testing.assert_array_equal(seg, want.segments)
        np.testing.assert_array_equal(feats, want.features)
        assert feats.shape == (seg.max() + 1, model.features.shape[1])
