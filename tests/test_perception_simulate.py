"""Over-segmentation simulator (§9.3): label frequencies against its distributions."""

import numpy as np
import pytest

from perception.classes import GRASS, GRAVEL, ROAD, SKY
from perception.simulate import (
    OversegConfig,
    draw_labels,
    experiment_config,
    label_space,
    majority_classes,
    simulate_frame,
    simulate_stream,
    superpixels,
)


def binom_pmf(n, q):
    from scipy import stats  # here, not at import: about 1 s of every worker's collection

    return stats.binom.pmf(np.arange(n), n - 1, q)


def test_label_space_numbering():
    sp = label_space(experiment_config(3))
    assert sp.n_labels == 17
    assert sp.names[:5] == ("grass/0", "grass/1", "grass/2", "grass/3", "gravel/0")
    assert sp.names[12:] == ("sky/0", "building/0", "unlabeled/0", "noise/0", "noise/1")
    np.testing.assert_array_equal(sp.offsets, [0, 4, 8, 12, 13, 14])
    np.testing.assert_array_equal(sp.noisy, [15, 16])
    assert label_space(experiment_config(1)).n_labels == 15


def test_experiment_configs_match_spec():
    c1, c2, c3 = (experiment_config(e) for e in (1, 2, 3))
    assert c1.p_good == 1.0 and c1.n_noisy == 0 and c1.confusion is None
    assert c2.p_good == 0.8 and c2.n_noisy == 2 and c2.confusion is None
    conf = c3.confusion_matrix()
    np.testing.assert_allclose(conf[GRASS, :3], (0.8, 0.1, 0.1))
    np.testing.assert_allclose(conf[GRAVEL, :3], (0.05, 0.8, 0.15))
    np.testing.assert_allclose(conf[ROAD, :3], (0.05, 0.15, 0.8))
    np.testing.assert_allclose(conf[SKY], np.eye(6)[SKY])
    for c in (c1, c2, c3):
        assert c.labels_per_class == (4, 4, 4, 1, 1, 1) and c.q == 0.8
    with pytest.raises(ValueError):
        experiment_config(4)


@pytest.mark.parametrize("true_class", [GRASS, GRAVEL, ROAD, SKY])
def test_label_frequencies_chi_square_experiment3(true_class):
    from scipy import stats  # here, not at import: about 1 s of every worker's collection

    cfg = experiment_config(3)
    sp = label_space(cfg)
    n = 40_000
    labels = draw_labels(np.full(n, true_class), cfg, np.random.default_rng(123 + true_class))
    observed = np.bincount(labels, minlength=sp.n_labels)
    expected = np.zeros(sp.n_labels)
    conf = cfg.confusion_matrix()
    for c, k in enumerate(cfg.labels_per_class):
        expected[sp.offsets[c] : sp.offsets[c] + k] = (
            cfg.p_good * conf[true_class, c] * binom_pmf(k, cfg.q)
        )
    expected[sp.noisy] = (1 - cfg.p_good) / cfg.n_noisy
    assert np.isclose(expected.sum(), 1.0)
    assert observed[expected == 0].sum() == 0
    pos = expected > 0
    res = stats.chisquare(observed[pos], n * expected[pos])
    assert res.pvalue > 1e-3, (observed, n * expected)


def test_experiment1_only_own_class_labels_with_binomial_indices():
    cfg = experiment_config(1)
    labels = draw_labels(np.full(20_000, GRAVEL), cfg, np.random.default_rng(5))
    assert labels.min() >= 4 and labels.max() <= 7
    freq = np.bincount(labels - 4, minlength=4) / len(labels)
    np.testing.assert_allclose(freq, binom_pmf(4, 0.8), atol=0.01)  # 0.008, .096, .384, .512


def test_majority_classes_ties_lowest():
    seg = np.array([[0, 0, 1, 1], [0, 2, 1, 1]])
    gt = np.array([[3, 3, 1, 2], [0, 0, 2, 2]])
    np.testing.assert_array_equal(majority_classes(seg, gt, 4), [3, 2, 0])


def test_simulate_frame_consistency_and_seed():
    gt = np.zeros((60, 80), dtype=np.int64)
    gt[:20] = SKY
    gt[20:, 40:] = GRAVEL
    gt[45:, :] = ROAD
    cfg = experiment_config(2, n_segments=120)
    a = simulate_frame(gt, cfg, np.random.default_rng(1))
    b = simulate_frame(gt, cfg, np.random.default_rng(1))
    np.testing.assert_array_equal(a.labels, b.labels)
    # One label per superpixel, equal to the drawn one.
    np.testing.assert_array_equal(a.labels, a.segment_label[a.segments])
    np.testing.assert_array_equal(a.majority, a.segment_class[a.segments])
    # SLIC on the colour-coded class image follows the class borders of blocks.
    assert (a.majority == gt).mean() > 0.99
    sp = label_space(cfg)
    cls = sp.label_class[a.segment_label]
    assert np.all((cls == a.segment_class) | (cls == -1))  # no confusion in experiment 2
    stream = simulate_stream([gt, gt], cfg, seed=7)
    assert len(stream) == 2 and stream[0].labels.shape == gt.shape


def test_superpixels_on_rgb_image():
    gt = np.zeros((30, 40), dtype=np.int64)
    img = np.zeros((30, 40, 3), dtype=np.uint8)
    img[:, 20:] = 255
    seg = superpixels(gt, 20, 10.0, image=img)
    assert seg.shape == gt.shape and seg.min() == 0
    with pytest.raises(ValueError):
        superpixels(gt, 20, 10.0, image=img[:, :10])


@pytest.mark.parametrize(
    "kwargs",
    [
        {"q": 1.5},
        {"p_good": -0.1},
        {"p_good": 0.5, "n_noisy": 0},
        {"labels_per_class": (0, 1)},
        {"labels_per_class": (1, 1), "confusion": ((1.0, 0.0),)},
        {"labels_per_class": (1, 1), "confusion": ((0.5, 0.4), (0.0, 1.0))},
        {"n_segments": 0},
    ],
)
def test_config_validation(kwargs):
    with pytest.raises(ValueError):
        OversegConfig(**kwargs)


def test_simulate_rejects_bad_ground_truth():
    cfg = experiment_config(1)
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError):
        simulate_frame(np.full((10, 10), 9), cfg, rng)
    with pytest.raises(ValueError):
        simulate_frame(np.zeros((10, 10), dtype=float), cfg, rng)
    with pytest.raises(TypeError):
        simulate_frame(np.zeros((10, 10), dtype=int), cfg, 0)
