"""Tests of the exposure-invariant USSL features (§9.5): against plain loops and by their
invariance to a common gain of the three channels."""

from __future__ import annotations

import numpy as np
import pytest
from skimage.color import rgb2lab
from skimage.feature import local_binary_pattern

from perception.ussl import BlockScaled, InvariantFeatures, USSLConfig, fit_stream
from perception.ussl.model import _label_metric


def _image_and_segments(seed: int = 0, h: int = 24, w: int = 32):
    rng = np.random.default_rng(seed)
    img = rng.integers(20, 120, size=(h, w, 3)).astype(np.uint8)
    img[:, w // 2 :, 1] //= 2  # a second colour on the right half
    seg = np.zeros((h, w), dtype=np.int64)
    seg[:, w // 2 :] = 1
    seg[h // 2 :, : w // 4] = 2
    return img, seg


def _soft_hist_loop(values: np.ndarray, n_bins: int) -> np.ndarray:
    """Each value (bin units) split linearly between its two nearest bin centres."""
    h = np.zeros(n_bins)
    for v in values.ravel():
        c = min(max(v - 0.5, 0.0), n_bins - 1.0)
        lo = int(np.floor(c))
        hi = min(lo + 1, n_bins - 1)
        h[lo] += 1.0 - (c - lo)
        h[hi] += c - lo
    return h / h.sum()


def test_invariant_features_against_a_loop():
    img, seg = _image_and_segments()
    img[0, 0] = 0  # a black pixel has the chromaticity of grey, (1/3, 1/3)
    ext = InvariantFeatures(bins=6, lbp_radii=(1.0,), smooth=0.0)
    f = ext(img, seg, 3)
    assert f.shape == (3, ext.dim) and ext.dim == 1 + 2 + 6 + 12 + 10
    lab = rgb2lab(img)
    rgb = img.astype(float)
    lbp = local_binary_pattern(
        np.clip(lab[..., 0] * 2.55, 0, 255).astype(np.uint8), 8, 1.0, method="uniform"
    )
    for s in range(3):
        m = seg == s
        tot = rgb[m].sum(1)
        r = np.array([a / t if t > 0 else 1 / 3 for a, t in zip(rgb[m, 0], tot, strict=True)])
        g = np.array([a / t if t > 0 else 1 / 3 for a, t in zip(rgb[m, 1], tot, strict=True)])
        ref = [[lab[m, 0].mean() / 100.0], [r.mean(), g.mean()]]
        ref.append(np.sqrt(_soft_hist_loop(lab[m, 0] / 100.0 * 6, 6)))
        lo, span = 1 / 3 - 0.25, 0.5
        ref += [np.sqrt(_soft_hist_loop((c - lo) / span * 6, 6)) for c in (r, g)]
        ref.append(np.sqrt(np.bincount(lbp[m].astype(int), minlength=10) / m.sum()))
        np.testing.assert_allclose(f[s], np.concatenate(ref), atol=1e-12)


def test_chromaticity_blocks_do_not_move_with_a_common_gain():
    img, seg = _image_and_segments(1)
    ext = InvariantFeatures()
    (a0, a1), (c0, c1) = ext.blocks()[1], ext.blocks()[3]
    dark, bright = ext(img, seg, 3), ext(img * 2, seg, 3)  # every value doubles exactly
    np.testing.assert_allclose(dark[:, a0:a1], bright[:, a0:a1], atol=1e-12)
    np.testing.assert_allclose(dark[:, c0:c1], bright[:, c0:c1], atol=1e-12)
    assert not np.allclose(dark[:, 0], bright[:, 0])  # the lightness does move


def test_invariant_distance_is_block_scaled_hellinger_against_a_loop():
    img, seg = _image_and_segments(2)
    ext = InvariantFeatures(scales=(0.5, 2.0, 1.0, 0.25, 4.0))
    f = ext(img, seg, 3)
    d = ext.distance(f[:, None], f[None])
    for i, j in ((0, 1), (1, 2), (0, 2)):
        total = 0.0
        for (lo, hi), v in zip(ext.blocks(), ext.scales, strict=True):
            total += sum((f[i, k] - f[j, k]) ** 2 for k in range(lo, hi)) / v
        assert d[i, j] == pytest.approx(np.sqrt(total / 5), rel=1e-12)
    np.testing.assert_allclose(np.diagonal(d), 0.0, atol=1e-12)
    # on a histogram block the Euclidean distance of square roots is the Hellinger distance
    lo, hi = ext.blocks()[4]
    p, q = f[0, lo:hi] ** 2, f[1, lo:hi] ** 2
    assert p.sum() == pytest.approx(len(ext.lbp_radii))  # one histogram per radius
    hell = np.sqrt(sum((np.sqrt(a) - np.sqrt(b)) ** 2 for a, b in zip(p, q, strict=True)))
    assert np.linalg.norm(f[0, lo:hi] - f[1, lo:hi]) == pytest.approx(hell, rel=1e-12)


def test_calibrate_takes_the_median_squared_block_distance_over_edges():
    rng = np.random.default_rng(3)
    ext = InvariantFeatures(bins=4, lbp_radii=(1.0,))
    f = rng.random((6, ext.dim))
    edges = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [4, 5]])
    cal = ext.calibrate(f, edges)
    for (lo, hi), v in zip(ext.blocks(), cal.scales, strict=True):
        sq = [sum((f[a, k] - f[b, k]) ** 2 for k in range(lo, hi)) for a, b in edges]
        assert v == pytest.approx(float(np.median(sq)), rel=1e-12)
    assert ext.calibrate(f, np.zeros((0, 2), dtype=int)) is ext
    with pytest.raises(ValueError, match="scales"):
        InvariantFeatures(scales=(1.0, 1.0))
    with pytest.raises(ValueError, match="chroma_range"):
        InvariantFeatures(chroma_range=0.5)


def test_label_metric_replaces_the_calibrated_scales_by_label_variances():
    from perception.ussl import LocalModels

    rng = np.random.default_rng(4)
    ext = InvariantFeatures(bins=4, lbp_radii=(1.0,), scales=(9.0, 9.0, 9.0, 9.0, 9.0))
    local = LocalModels(rng.random((8, ext.dim)), np.ones(8), np.zeros(8, int), np.zeros(1), ())
    labels = np.array([0, 0, 0, 0, 1, 1, 1, 1])
    scaled = _label_metric(ext, local, labels)
    assert isinstance(scaled, BlockScaled) and scaled.base is ext
    for (lo, hi), v in zip(ext.blocks(), scaled.variances, strict=True):
        x = local.features[:, lo:hi]
        mu = np.stack([x[labels == c].mean(0) for c in (0, 1)])
        ref = np.mean([((x[i] - mu[labels[i]]) ** 2).sum() for i in range(8)])
        assert v == pytest.approx(ref, rel=1e-12)


def test_fit_stream_with_invariant_features_separates_two_terrains_in_fading_light():
    # a red-brown and a green terrain; the light falls to half over the stream
    rng = np.random.default_rng(5)
    h, w, frames, truth = 36, 48, [], []
    for t in range(8):
        img = np.empty((h, w, 3))
        img[:, : w // 2] = np.array([0.55, 0.40, 0.28])
        img[:, w // 2 :] = np.array([0.25, 0.50, 0.18])
        img *= (1 + 0.05 * rng.standard_normal((h, w, 1))) * (1.0 - 0.5 * t / 7)
        frames.append((np.clip(img, 0, 1) * 255).astype(np.uint8))
        gt = np.zeros((h, w), dtype=np.int64)
        gt[:, w // 2 :] = 1
        truth.append(gt)
    cfg = USSLConfig(n_segments=30, window=4, features="invariant", merge_rule="history",
                     majority=True, label_z=2.0)  # fmt: skip
    assert isinstance(cfg.extractor(), InvariantFeatures)
    res = fit_stream(frames, cfg)
    joint = np.zeros((2, res.n_labels))
    np.add.at(joint, (np.stack(truth).ravel(), res.labels.ravel()), 1)
    assert joint[0].argmax() != joint[1].argmax()
    purity = joint.max(0) / np.maximum(joint.sum(0), 1)
    assert (purity * joint.sum(0)).sum() / joint.sum() > 0.95
    assert isinstance(res.model.extractor, BlockScaled)  # label variances after label_z


def test_seed_components_by_hand():
    from perception.ussl.labels import seed_components

    # components A = {0.0, 0.2}, B = {1.0, 1.2}, C = {0.15}, D = {5.0} (one feature): the
    # chains' members lie 0.1 from their prototypes (mean 0.1, sd 0), so lim = 0.1; A and B
    # start groups, C (0.05 from A) joins A, D (3.9 from B) starts its own
    f = np.array([[0.0], [0.2], [1.0], [1.2], [0.15], [5.0]])
    comp = np.array([0, 0, 1, 1, 2, 3])
    got = seed_components(f, np.ones(6), comp, z=2.0)
    assert got.tolist() == [0, 0, 1, 1, 0, 2]
    # unequal spreads: members at 0.2 (A) and 0.05 (B) from their prototypes, sizes 1:
    # m = 0.125, sd = 0.075, so lim = 0.2 at z = 1 and 0.125 at z = 0
    f = np.array([[0.0], [0.4], [1.0], [1.1], [0.35]])
    comp = np.array([0, 0, 1, 1, 2])
    d = [0.2, 0.2, 0.05, 0.05]
    m = sum(d) / 4
    sd = np.sqrt(sum((x - m) ** 2 for x in d) / 4)
    assert m + sd == pytest.approx(0.2) and m == pytest.approx(0.125)
    assert seed_components(f, np.ones(5), comp, z=1.0).tolist() == [0, 0, 1, 1, 0]  # 0.15 <= 0.2
    assert seed_components(f, np.ones(5), comp, z=0.0).tolist() == [0, 0, 1, 1, 2]  # > 0.125
    with pytest.raises(ValueError, match="z must be"):
        seed_components(f, np.ones(5), comp, z=-1.0)
    with pytest.raises(ValueError, match="seed_z"):
        USSLConfig(seed_z=-1.0)
