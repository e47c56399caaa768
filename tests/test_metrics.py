"""core.metrics on hand-made cases whose answers are worked out by hand."""

import math

import numpy as np
import pytest

from contour_mocap.core import metrics
from contour_mocap.core.errors import InputError


def test_iou_of_two_overlapping_squares():
    a = np.zeros((10, 10), bool)
    b = np.zeros((10, 10), bool)
    a[0:4, 0:4] = True   # 16 pixels
    b[2:6, 2:6] = True   # 16 pixels, 4 shared
    assert metrics.silhouette_iou(a, b) == pytest.approx(4 / 28)
    assert metrics.silhouette_iou(a, a) == 1.0
    assert metrics.silhouette_iou(a, ~a) == 0.0


def test_iou_of_empty_masks_is_one_and_shapes_must_match():
    empty = np.zeros((3, 3), bool)
    assert metrics.silhouette_iou(empty, empty) == 1.0
    with pytest.raises(InputError):
        metrics.silhouette_iou(empty, np.zeros((3, 4), bool))


def test_pck_scale_is_root_of_mask_area():
    mask = np.zeros((20, 20), bool)
    mask[:5, :5] = True
    assert metrics.pck_scale(mask) == 5.0


def test_pck_counts_visible_annotated_joints_within_threshold():
    truth = np.array([[[0.0, 0.0], [10.0, 0.0], [20.0, 0.0], [np.nan, np.nan]]])
    predicted = np.array([[[0.5, 0.0], [10.0, 3.0], [np.nan, np.nan], [5.0, 5.0]]])
    visible = np.array([[True, True, True, True]])
    scales = np.array([10.0])
    # threshold 0.1 -> 1 px: joint 0 (0.5 px) hits, joint 1 (3 px) misses, joint 2 missing prediction
    # misses, joint 3 has no truth and is not counted: 1 of 3
    assert metrics.pck(predicted, truth, visible, scales, 0.1) == pytest.approx(1 / 3)
    # threshold 0.3 -> 3 px: joints 0 and 1 hit (3 px is within): 2 of 3
    assert metrics.pck(predicted, truth, visible, scales, 0.3) == pytest.approx(2 / 3)


def test_pck_ignores_invisible_joints_and_scales_per_frame():
    truth = np.array([[[0.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]]])
    predicted = np.array([[[4.0, 0.0], [100.0, 0.0]], [[4.0, 0.0], [4.0, 0.0]]])
    visible = np.array([[True, False], [True, True]])
    scales = np.array([50.0, 10.0])  # 0.1 * scale: 5 px in frame 0, 1 px in frame 1
    assert metrics.pck(predicted, truth, visible, scales, 0.1) == pytest.approx(1 / 3)
    assert math.isnan(metrics.pck(predicted, truth, np.zeros((2, 2), bool), scales, 0.1))


def test_angle_error_wraps_around_the_circle():
    truth = np.radians([[179.0, -90.0, 0.0]])
    predicted = np.radians([[-179.0, 270.0, 10.0]])
    assert metrics.angle_errors_deg(predicted, truth)[0] == pytest.approx([2.0, 0.0, 10.0], abs=1e-9)
    assert metrics.mean_angle_error_deg(predicted, truth) == pytest.approx(4.0)


def test_angle_error_skips_unknown_truth_and_punishes_missing_predictions():
    truth = np.array([[0.0, np.nan, 1.0]])
    predicted = np.array([[np.nan, 0.5, 1.0]])
    assert metrics.mean_angle_error_deg(predicted, truth) == pytest.approx(90.0)
    assert math.isnan(metrics.mean_angle_error_deg(predicted, np.full((1, 3), np.nan)))


def test_wrapped_angle_range():
    values = metrics.wrap_angle(np.linspace(-20, 20, 101))
    assert values.min() >= -math.pi and values.max() < math.pi
