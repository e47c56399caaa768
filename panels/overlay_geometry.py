"""What the model-contour overlay draws, as plain arrays: the reference model's projected
silhouette outline(s) and its bones, for one pose and one camera.

Pure (numpy + OpenCV + core, no bpy), so it is tested without a window. The silhouette is the
tracker's own (core.fit.silhouette_of: linear blend skinning, projection, rasterization), so what
the artist sees is what the tracker matches against the mask.
"""

from dataclasses import dataclass

import cv2
import numpy as np

from ..core.fit import joints_of, silhouette_of
from ..core.silhouette import bounding_box, project
from ..core.skeleton import forward_kinematics
from ..core.skinning import linear_blend_skinning


@dataclass
class OverlayGeometry:
    outlines: list       # closed polylines, each (N, 2) float pixels (origin top-left, y down)
    bones: np.ndarray    # (J, 2, 2) projected head and tail of every deforming bone, pixels


def overlay_geometry(model, basis, P, shape):
    """Outline polylines and bone segments of `model` (core TrackerModel) posed by `basis`
    (J, 4, 4) seen through P (3, 4) on an image of `shape` (H, W). Outline points are the centres
    of the silhouette's boundary pixels (cv2.findContours gives their indices)."""
    world = forward_kinematics(model.skeleton, basis, root=model.armature_matrix)
    vertices = linear_blend_skinning(model.rest_vertices, model.skin, world @ model.inverse_rest,
                                     model.skeleton.deform)
    box = bounding_box(project(P, vertices)[0], shape)  # rasterizing only the model's box is ~3x faster
    mask = silhouette_of(model, world, P, shape, box)
    outlines = []
    if mask.size:
        contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        outlines = [c.reshape(-1, 2).astype(np.float64) + (box[0] + 0.5, box[1] + 0.5) for c in contours]
    heads, tails = joints_of(model, world, P)
    deform = np.asarray(model.skeleton.deform, bool)
    bones = np.stack([heads, tails], axis=1)[deform]
    return OverlayGeometry(outlines, bones[np.isfinite(bones).all(axis=(1, 2))])


def to_frame_fractions(points, shape):
    """Pixels (origin top-left) -> 0..1 of the frame from the bottom-left (Clip Editor view space)."""
    height, width = shape
    points = np.asarray(points, np.float64)
    return np.stack([points[..., 0] / width, 1.0 - points[..., 1] / height], axis=-1)
