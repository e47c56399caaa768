"""The subject's silhouette as fields a least-squares fit can use: the mask at the working scale,
its signed distance to the outline (negative inside, positive outside, pixels) with the
gradient, and samples of its outer outline.

A model outline point c sitting on the subject's outline has sdf(c) = 0, so sdf(c) is a residual
whose derivative is the field's gradient; the outline samples give the reverse term (every part
of the subject must have a model outline point near it), which pulls a limb into subject regions
the model does not reach yet.
"""

from dataclasses import dataclass

import cv2
import numpy as np

from .errors import InputError
from .silhouette import outer_outline


@dataclass
class SubjectField:
    scale: float             # working pixels per image pixel
    mask: np.ndarray         # (h, w) bool at the working scale
    sdf: np.ndarray          # (h, w, 3) float32: the signed distance (working pixels), d/dx, d/dy
    outline: np.ndarray      # (m, 2) float outline samples, pixel centres, working pixels
    area: float              # mask area in working pixels

    def sample(self, xy):
        """Bilinear sdf and gradient at working-pixel positions (n, 2) (pixel centres at +0.5);
        positions outside the image take the border's value plus the distance beyond it."""
        h, w = self.sdf.shape[:2]
        x = xy[:, 0] - 0.5
        y = xy[:, 1] - 0.5
        cx, cy = np.minimum(np.maximum(x, 0), w - 1.001), np.minimum(np.maximum(y, 0), h - 1.001)
        x0, y0 = np.floor(cx).astype(np.int64), np.floor(cy).astype(np.int64)
        fx, fy = (cx - x0)[:, None], (cy - y0)[:, None]
        # the four neighbours' (distance, d/dx, d/dy) in one gather
        corners = self.sdf.reshape(-1, 3).take((y0 * w + x0)[:, None] + np.array([0, 1, w, w + 1]), axis=0)
        rest_x = 1 - fx
        top = corners[:, 0] * rest_x + corners[:, 1] * fx
        bottom = corners[:, 2] * rest_x + corners[:, 3] * fx
        value = top * (1 - fy) + bottom * fy
        beyond = np.hypot(x - cx, y - cy)
        return value[:, 0] + beyond, np.ascontiguousarray(value[:, 1:])


def subject_field(mask, scale=0.5, outline_step=2):
    """The fields of a bool (H, W) mask at `scale` (area-averaged, then thresholded at half)."""
    mask = np.asarray(mask, bool)
    if mask.ndim != 2 or not mask.any():
        raise InputError("the subject mask is empty")
    if scale != 1.0:
        size = (max(1, int(round(mask.shape[1] * scale))), max(1, int(round(mask.shape[0] * scale))))
        small = cv2.resize(mask.astype(np.float32), size, interpolation=cv2.INTER_AREA) >= 0.5
        if not small.any():
            small = cv2.resize(mask.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST) > 0
    else:
        small = mask
    inside = cv2.distanceTransform(small.astype(np.uint8), cv2.DIST_L2, 5)
    outside = cv2.distanceTransform((~small).astype(np.uint8), cv2.DIST_L2, 5)
    # the outline lies between the last inside and the first outside pixel centres
    sdf = np.where(small, 0.5 - inside, outside - 0.5).astype(np.float32)
    # one array, so that a sample reads the distance and its gradient together
    field = np.empty(sdf.shape + (3,), np.float32)
    field[..., 0] = sdf
    field[..., 1] = cv2.Sobel(sdf, cv2.CV_32F, 1, 0, ksize=3, scale=1 / 8)
    field[..., 2] = cv2.Sobel(sdf, cv2.CV_32F, 0, 1, ksize=3, scale=1 / 8)
    outline = outer_outline(small)[::max(1, int(outline_step))] + 0.5
    return SubjectField(scale, small, field, outline.astype(np.float64), float(np.count_nonzero(small)))
