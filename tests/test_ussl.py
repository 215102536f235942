"""Tests of the unsupervised scene labeler (§9.5, (4.14)-(4.19))."""

from __future__ import annotations

import numpy as np
import pytest
from skimage import data

from perception.ussl import (
    ColourTextureFeatures,
    FeatureExtractor,
    USSLConfig,
    agglomerate,
    fit_stream,
    frame_superpixels,
    global_labels,
    prune_edges,
    rag_edges,
    similarity,
    temporal_edges,
    window_starts,
)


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
