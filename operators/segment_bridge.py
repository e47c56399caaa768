"""What the artist draws in Blender, as core arrays: Mask datablocks, boxes, annotation strokes.

Pixel coordinates in core are x right, y down from the top-left corner (OpenCV). Blender keeps
clip-space things bottom-up in 0..1 of the frame: annotation points on a clip (normalized frame
coordinates) and Mask points, whose y is additionally squeezed by the frame's aspect (Blender's
BKE_mask_coord_from_frame: for a wide frame, y_mask = (y - 0.5) * height / width + 0.5).
"""

from pathlib import Path

import bpy
import numpy as np

from ..core.errors import InputError
from ..core.frames import FrameSource

_BEZIER_STEPS = 12


def clip_source(clip):
    """A FrameSource over the clip's footage: its image folder, or its video file."""
    path = Path(bpy.path.abspath(clip.filepath, library=clip.library))
    if clip.source == 'SEQUENCE':
        path = path.parent
    if not path.exists():
        raise InputError(f"the footage of clip {clip.name!r} was not found at {path}")
    return FrameSource(path)


def clip_index(clip, frame):
    """0-based index into the clip's footage of a scene frame."""
    return frame - clip.frame_start + clip.frame_offset


def normalized_to_pixels(points, size):
    """(N, 2) bottom-up 0..1 frame coordinates to (N, 2) OpenCV pixels."""
    width, height = size
    points = np.asarray(points, np.float64).reshape(-1, 2)
    return np.column_stack((points[:, 0] * width, (1.0 - points[:, 1]) * height))


def mask_space_to_normalized(points, size):
    """Undo the aspect squeeze of Mask coordinates (inverse of BKE_mask_coord_from_frame)."""
    width, height = size
    points = np.array(points, np.float64).reshape(-1, 2)
    if width > height:
        points[:, 1] = (points[:, 1] - 0.5) * width / height + 0.5
    elif height > width:
        points[:, 0] = (points[:, 0] - 0.5) * height / width + 0.5
    return points


def _bezier(p0, h0, h1, p1, steps=_BEZIER_STEPS):
    t = np.linspace(0.0, 1.0, steps, endpoint=False)[:, None]
    return ((1 - t) ** 3) * p0 + 3 * ((1 - t) ** 2) * t * h0 + 3 * (1 - t) * t ** 2 * h1 + t ** 3 * p1


def mask_polygons(mask, size):
    """The closed splines of a Mask datablock's visible layers as pixel polygons."""
    polygons = []
    for layer in mask.layers:
        if layer.hide:
            continue
        for spline in layer.splines:
            points = list(spline.points)
            if len(points) < 2:
                continue
            outline = []
            for i, point in enumerate(points):
                after = points[(i + 1) % len(points)]
                if i == len(points) - 1 and not spline.use_cyclic:
                    outline.append(np.array([point.co[:]]))
                    break
                outline.append(_bezier(np.array(point.co[:]), np.array(point.handle_right[:]),
                                       np.array(after.handle_left[:]), np.array(after.co[:])))
            outline = np.vstack(outline)
            polygons.append(normalized_to_pixels(mask_space_to_normalized(outline, size), size))
    return polygons


def rasterize_mask(mask, size):
    """A Mask datablock filled as a bool array (height, width)."""
    import cv2

    width, height = size
    canvas = np.zeros((height, width), np.uint8)
    polygons = mask_polygons(mask, size)
    if not polygons:
        raise InputError(f"the mask {mask.name!r} has no spline with at least two points")
    for polygon in polygons:
        cv2.fillPoly(canvas, [np.rint(polygon).astype(np.int32)], 1)
    return canvas > 0


def box_pixels(box_min, box_max, size):
    """A box given by two bottom-up 0..1 corners as (x0, y0, x1, y1) pixels."""
    corners = normalized_to_pixels([box_min, box_max], size)
    return (corners[:, 0].min(), corners[:, 1].min(), corners[:, 0].max(), corners[:, 1].max())


def annotation_strokes(clip, layer_name, frame):
    """The strokes of one annotation layer of the clip shown on `frame`, as pixel polylines."""
    annotation = clip.annotation
    if annotation is None:
        return []
    layer = next((l for l in annotation.layers if l.info == layer_name), None)
    if layer is None:
        return []
    shown = [f for f in layer.frames if f.frame_number <= frame]
    if not shown:
        return []
    current = max(shown, key=lambda f: f.frame_number)
    size = tuple(clip.size)
    return [normalized_to_pixels([p.co[:2] for p in stroke.points], size)
            for stroke in current.strokes if len(stroke.points)]
