"""Segmentation metrics (§9.4, (4.6)-(4.12)) on tiny streams with known answers."""

import math

import numpy as np
import pytest

from perception.metrics import (
    conditional_entropies,
    joint_counts,
    segmentation_accuracy,
    segmentation_metrics,
)


def test_perfect_segmentation():
    gt = [np.array([[0, 0, 1], [1, 2, 2]]), np.array([[2, 2, 2], [0, 1, 1]])]
    m = segmentation_metrics(gt, [g + 5 for g in gt])  # labels are any ids
    np.testing.assert_allclose(m.accuracy, [1.0, 1.0, 1.0])
    assert m.mean_accuracy == 1.0 and m.over_entropy == 0.0 and m.under_entropy == 0.0


def test_over_segmentation_one_bit():
    # Each class split evenly into two labels: H(S|T) = 1 bit, H(T|S) = 0, accuracy 1.
    gt = [np.array([[0, 0, 1, 1]]), np.array([[0, 0, 1, 1]])]
    lab = [np.array([[0, 1, 2, 3]]), np.array([[1, 0, 3, 2]])]
    m = segmentation_metrics(gt, lab)
    assert m.over_entropy == pytest.approx(1.0) and m.under_entropy == pytest.approx(0.0)
    np.testing.assert_allclose(m.accuracy, [1.0, 1.0])


def test_under_segmentation_one_bit_and_accuracy_ties():
    # Two equal classes in one label: H(T|S) = 1 bit; the label belongs to class 0 (tie).
    gt = [np.array([[0, 1], [0, 1]])]
    lab = [np.zeros((2, 2), dtype=int)]
    m = segmentation_metrics(gt, lab)
    assert m.under_entropy == pytest.approx(1.0) and m.over_entropy == pytest.approx(0.0)
    np.testing.assert_allclose(m.accuracy, [1.0, 0.0])
    assert m.mean_accuracy == pytest.approx(0.5)


def test_hand_computed_stream():
    # Joint counts n[class, label] built over two frames:
    #   class 0: label 0 x3, label 1 x1 ; class 1: label 1 x2, label 2 x2
    f1_gt = np.array([0, 0, 0, 1, 1, -1])  # -1 ignored
    f1_lb = np.array([0, 0, 1, 1, 2, 0])
    f2_gt = np.array([0, 1, 1, 0])
    f2_lb = np.array([0, 1, 2, -1])  # -1 ignored
    joint = joint_counts([f1_gt, f2_gt], [f1_lb, f2_lb])
    np.testing.assert_array_equal(joint, [[3, 1, 0], [0, 2, 2]])
    # Label 0 -> class 0, label 1 -> class 1 (2 > 1), label 2 -> class 1.
    np.testing.assert_allclose(segmentation_accuracy(joint), [3 / 4, 4 / 4])
    n = 8
    h_st = (
        -(3 * math.log2(3 / 4) + 1 * math.log2(1 / 4) + 2 * math.log2(2 / 4) + 2 * math.log2(2 / 4))
        / n
    )
    h_ts = (
        -(3 * math.log2(3 / 3) + 1 * math.log2(1 / 3) + 2 * math.log2(2 / 3) + 2 * math.log2(2 / 2))
        / n
    )
    got = conditional_entropies(joint)
    assert got == pytest.approx((h_st, h_ts))


def test_absent_class_is_nan_and_sizes():
    joint = joint_counts([np.array([0, 0, 2])], [np.array([1, 1, 0])], n_classes=4, n_labels=3)
    assert joint.shape == (4, 3)
    acc = segmentation_accuracy(joint)
    assert np.isnan(acc[1]) and np.isnan(acc[3]) and acc[0] == 1.0 and acc[2] == 1.0


def test_metrics_reject_bad_input():
    with pytest.raises(ValueError, match="shape"):
        joint_counts([np.zeros((2, 2), int)], [np.zeros((2, 3), int)])
    with pytest.raises(ValueError, match="empty"):
        joint_counts([], [])
    with pytest.raises(ValueError, match="integer"):
        joint_counts([np.zeros(3)], [np.zeros(3, int)])
    with pytest.raises(ValueError, match="out of range"):
        joint_counts([np.array([3])], [np.array([0])], n_classes=2)
    with pytest.raises(ValueError, match="zero"):
        conditional_entropies(np.zeros((2, 2)))
    with pytest.raises(ValueError):
        segmentation_accuracy(np.array([[1.0, -1.0]]))
