"""Masks for a key frame from what the artist draws: a box, or keep/remove strokes.

The first frame may start from a box (GrabCut's own rectangle start) or from strokes alone
(the box around the keep strokes). A correction starts from the frame's current mask; the keep
strokes become sure subject, the remove strokes sure background, and GrabCut re-cuts the rest.
Strokes are polylines in pixel coordinates (x right, y down) of the full-size frame.
"""

import cv2
import numpy as np

from .errors import InputError
from .segment import SegmentSettings, check_key_mask, clean
from .segment_colour import RNG_SEED

_ITERATIONS = 4


def rasterize_strokes(shape, strokes, width):
    """Bool mask of polylines (each an (N, 2) array of x, y pixels) drawn `width` pixels wide."""
    canvas = np.zeros(shape[:2], np.uint8)
    thickness = max(int(round(width)), 1)
    for stroke in strokes:
        points = np.rint(np.asarray(stroke, np.float64).reshape(-1, 2)).astype(np.int32)
        if len(points) == 1:
            cv2.circle(canvas, tuple(int(v) for v in points[0]), max(thickness // 2, 1), 1, -1)
        elif len(points) > 1:
            cv2.polylines(canvas, [points], False, 1, thickness)
    return canvas > 0


def _check_image(image):
    if image is None or np.asarray(image).ndim != 3:
        raise InputError("the frame to segment is not a colour image")


def mask_from_box(image, box, keep=None, remove=None):
    """GrabCut from a box (x0, y0, x1, y1) in pixels, with optional sure keep/remove masks."""
    _check_image(image)
    height, width = image.shape[:2]
    x0, y0, x1, y1 = (int(round(v)) for v in box)
    x0, x1 = sorted((max(0, min(x0, width)), max(0, min(x1, width))))
    y0, y1 = sorted((max(0, min(y0, height)), max(0, min(y1, height))))
    if x1 - x0 < 4 or y1 - y0 < 4:
        raise InputError(f"the box {box} is too small or outside the {width}x{height} frame")
    if (x1 - x0) * (y1 - y0) > 0.99 * width * height:
        raise InputError("the box covers the whole frame: it leaves no background to learn from")
    labels = np.full((height, width), cv2.GC_BGD, np.uint8)
    labels[y0:y1, x0:x1] = cv2.GC_PR_FGD
    return _grabcut(image, labels, keep, remove)


def mask_from_strokes(image, keep, remove=None, margin=0.15):
    """GrabCut from keep strokes alone: the box around them, grown by `margin` of its size."""
    _check_image(image)
    if keep is None or not keep.any():
        raise InputError("there are no keep strokes to start the segmentation from")
    ys, xs = np.nonzero(keep)
    grow_x, grow_y = margin * (xs.max() - xs.min() + 1) + 8, margin * (ys.max() - ys.min() + 1) + 8
    box = (xs.min() - grow_x, ys.min() - grow_y, xs.max() + grow_x, ys.max() + grow_y)
    return mask_from_box(image, box, keep, remove)


def correct_mask(image, mask, keep=None, remove=None, band=24):
    """Re-cut a frame from its current mask with the artist's keep/remove strokes."""
    _check_image(image)
    mask = np.asarray(mask) > 0
    if mask.shape != image.shape[:2]:
        raise InputError("the mask to correct is not the frame's size")
    region = mask | (keep if keep is not None else False)
    if not np.any(region):
        raise InputError("there is nothing to correct: the mask is empty and there are no keep strokes")
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * band + 1, 2 * band + 1))
    near = cv2.dilate(region.astype(np.uint8), disc) > 0
    labels = np.full(mask.shape, cv2.GC_BGD, np.uint8)
    labels[near] = cv2.GC_PR_BGD
    labels[mask] = cv2.GC_PR_FGD
    return _grabcut(image, labels, keep, remove, approved=mask)


def _grabcut(image, labels, keep, remove, approved=None):
    """GrabCut from `labels` with the strokes as sure labels. Pieces of the cut stay when they
    hold a keep stroke or lie mostly within `approved` (a correction's current mask: the artist
    drew strokes only where it was wrong); without either, only the largest piece stays."""
    if keep is not None:
        labels[keep] = cv2.GC_FGD
    if remove is not None:
        labels[remove] = cv2.GC_BGD
    subject = (labels == cv2.GC_FGD) | (labels == cv2.GC_PR_FGD)
    if not subject.any():
        raise InputError("the strokes remove the whole subject")
    rows = np.flatnonzero((labels != cv2.GC_BGD).any(axis=1))
    cols = np.flatnonzero((labels != cv2.GC_BGD).any(axis=0))
    margin = 16
    y0, y1 = max(rows[0] - margin, 0), min(rows[-1] + margin + 1, labels.shape[0])
    x0, x1 = max(cols[0] - margin, 0), min(cols[-1] + margin + 1, labels.shape[1])
    crop_labels = labels[y0:y1, x0:x1].copy()
    if (crop_labels == cv2.GC_BGD).sum() + (crop_labels == cv2.GC_PR_BGD).sum() == 0:
        raise InputError("the box or strokes leave no background to learn from")
    crop = np.ascontiguousarray(image[y0:y1, x0:x1])
    cv2.setRNGSeed(RNG_SEED)
    try:
        cv2.grabCut(crop, crop_labels, None, np.zeros((1, 65)), np.zeros((1, 65)), _ITERATIONS,
                    cv2.GC_INIT_WITH_MASK)
    except cv2.error as error:  # too few distinct colours for its GMMs (a flat region)
        raise InputError(f"GrabCut cannot cut this frame from the box or strokes ({error.err})") from error
    result = np.zeros(labels.shape, bool)
    result[y0:y1, x0:x1] = (crop_labels == cv2.GC_FGD) | (crop_labels == cv2.GC_PR_FGD)
    has_keep = keep is not None and keep.any()
    if approved is not None:
        kept = clean(result, approved | keep if has_keep else approved, SegmentSettings())
        result = kept | _pieces_touching(result, keep) if has_keep else kept
    elif has_keep:
        result = clean(result, keep, SegmentSettings())
    else:
        result = clean(result, result, SegmentSettings(keep="largest"))
    if has_keep:
        result |= keep
    return check_key_mask(result, labels.shape, "the mask cut from the box or strokes")


def _pieces_touching(mask, strokes):
    """The connected pieces of `mask` that hold a stroke pixel."""
    count, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    touched = np.unique(labels[strokes & mask])
    return np.isin(labels, touched[touched > 0])
