"""Accuracy measures of a tracked pose: silhouette overlap and in-plane joint angles."""

import numpy as np

from .errors import InputError


def silhouette_iou(a, b):
    """Intersection over union of two bool masks of one size (1.0 when both are empty)."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    if a.shape != b.shape:
        raise InputError(f"masks differ in size: {a.shape} and {b.shape}")
    union = np.count_nonzero(a | b)
    return 1.0 if union == 0 else np.count_nonzero(a & b) / union


def in_plane_angles(heads, tails, subject_matrix):
    """Angle (radians) of each bone's direction projected into the subject frame's x-y plane,
    and the length of that projection; heads, tails (..., J, 3) world points."""
    frame = np.asarray(subject_matrix, np.float64)
    axes = frame[:3, :3] / np.linalg.norm(frame[:3, :3], axis=0)
    direction = (np.asarray(tails) - np.asarray(heads)) @ axes
    return np.arctan2(direction[..., 1], direction[..., 0]), np.hypot(direction[..., 0], direction[..., 1])


def wrap_angle(angle):
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def joint_angle_errors(estimated, truth, parents, bones):
    """|error| of in-plane joint angles (bone angle minus parent angle) for `bones`, from in-plane
    bone angles (..., J); a root bone's joint angle is its absolute angle."""
    bones = np.asarray(bones, np.int64)
    parents = np.asarray(parents, np.int64)

    def joint(angles):
        parent = parents[bones]
        base = np.where(parent >= 0, angles[..., np.maximum(parent, 0)], 0.0)
        return angles[..., bones] - base

    return np.abs(wrap_angle(joint(estimated) - joint(truth)))


# --- benchmark scores (bench/run.py). A missing prediction counts against the method: a NaN
# predicted joint is a miss, a NaN predicted angle the worst error (180 degrees).

def pck_scale(truth_mask):
    """PCK's length unit for one frame: the square root of the ground-truth mask's area (pixels)."""
    return float(np.sqrt(np.count_nonzero(truth_mask)))


def pck_candidates(truth, visible):
    """(F, J) bool: the joints PCK counts (visible, with a finite ground-truth position)."""
    return np.asarray(visible, bool) & np.all(np.isfinite(np.asarray(truth, np.float64)), axis=-1)


def keypoint_hits(predicted, truth, visible, scales, threshold):
    """(F, J) bool: a candidate joint predicted within `threshold * scales[f]` pixels.
    predicted, truth (F, J, 2) pixels with NaN for none; visible (F, J); scales (F,)."""
    distance = np.linalg.norm(np.asarray(predicted, np.float64) - np.asarray(truth, np.float64), axis=-1)
    limit = threshold * np.asarray(scales, np.float64)[:, None]
    with np.errstate(invalid="ignore"):
        close = distance <= limit
    return close & pck_candidates(truth, visible)


def pck(predicted, truth, visible, scales, threshold):
    """Share of candidate joints predicted within the threshold; NaN when there are none."""
    count = np.count_nonzero(pck_candidates(truth, visible))
    if count == 0:
        return float("nan")
    return np.count_nonzero(keypoint_hits(predicted, truth, visible, scales, threshold)) / count


def angle_errors_deg(predicted, truth):
    """|wrapped difference| in degrees where the truth is known (NaN elsewhere); a NaN prediction
    scores 180."""
    p, t = np.asarray(predicted, np.float64), np.asarray(truth, np.float64)
    error = np.where(np.isnan(p), 180.0, np.degrees(np.abs(wrap_angle(p - t))))
    return np.where(np.isnan(t), np.nan, error)


def mean_angle_error_deg(predicted, truth):
    """Mean in-plane angle error (degrees) over every known (frame, bone); NaN if none."""
    error = angle_errors_deg(predicted, truth)
    known = ~np.isnan(error)
    return float(error[known].mean()) if known.any() else float("nan")
