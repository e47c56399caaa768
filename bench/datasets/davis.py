"""`davis:<sequence>`: DAVIS 2016 480p footage and masks, read in place, with BADJA joints.

The camera is unknown and fixed. We declare a pinhole with focal = image width (about a 53
degree horizontal field of view, a typical phone or camcorder wide setting) and the principal
point at the centre, placed at the world origin looking along +Y with +Z up (Blender rotation
90 degrees about X), so the world keeps Blender's convention that +Z is up. The subject frame is
the vertical plane facing the camera at the depth where the first annotated frame's mask spans
`BODY_LENGTH` metres; its origin sits below the mask's centroid at the mask's lowest row (the
ground), x points the way the animal faces in that frame (`faces_right`), y up, z = x cross y.
These are assumptions, not measurements: a reference model is scaled to fit anyway.
"""

from pathlib import Path

import cv2
import numpy as np

from contour_mocap.core.camera import FrameCamera, Intrinsics
from contour_mocap.core.errors import InputError
from contour_mocap.core.subject_frame import SubjectFrame

from . import badja
from .contract import intrinsics_to_json, matrix_to_json, points_to_json, write_meta

BODY_LENGTH = 1.0  # metres spanned by the initial mask's width (a medium dog, nose to tail tip)
CAMERA_TO_WORLD = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0],
                            [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
FPS = 24.0


def sequence_folders(data_root, sequence):
    base = Path(data_root) / "davis2016_480p"
    return base / "JPEGImages" / "480p" / sequence, base / "Annotations" / "480p" / sequence


def faces_right(xy, names):
    """Whether the animal faces image-right: its fore end (head, neck, fore legs) lies right of
    its hind end (tail, hind legs), by the mean x of whichever of them are annotated."""
    fore = [i for i, n in enumerate(names) if n.startswith("upper_") or n in ("neck_lower", "jaw", "nose")
            or n.endswith("_ear")]
    hind = [i for i, n in enumerate(names) if n.startswith(("lower_", "tail_"))]
    front, back = np.nanmean(xy[fore, 0]), np.nanmean(xy[hind, 0])
    return bool(np.isnan(front) or np.isnan(back) or front >= back)


def subject_frame(camera, mask, facing_right):
    """The vertical plane facing the camera at a depth where the mask spans BODY_LENGTH."""
    rows, cols = np.nonzero(mask)
    depth = camera.intrinsics.focal * BODY_LENGTH / max(cols.max() - cols.min() + 1, 1)
    foot = np.array([[cols.mean() + 0.5, rows.max() + 1.0]])
    origin = camera.back_project(foot, depth)[0]
    right = camera.camera_to_world[:3, 0]
    up = camera.camera_to_world[:3, 1]
    return SubjectFrame.from_axes(origin, right if facing_right else -right, up)


def build(sequence, out_dir, data_root):
    """Write dataset.json for one DAVIS sequence into out_dir (frames and masks stay in place)."""
    images_dir, masks_dir = sequence_folders(data_root, sequence)
    images = sorted(images_dir.glob("*.jpg"))
    if not images:
        raise InputError(f"no DAVIS frames for {sequence!r} in {images_dir}")
    if not badja.annotation_file(data_root, sequence).is_file():
        raise InputError(f"no BADJA annotations for {sequence!r} in {data_root}")
    stems = [p.stem for p in images]
    masks = [masks_dir / f"{s}.png" for s in stems]
    height, width = cv2.imread(str(images[0]), cv2.IMREAD_GRAYSCALE).shape
    intrinsics = Intrinsics(width, height, float(width), width / 2.0, height / 2.0)
    camera = FrameCamera(intrinsics, CAMERA_TO_WORLD)

    annotations = badja.load(data_root, sequence, width, height)
    count = len(badja.JOINTS)
    pixels, visible = [], []
    for stem in stems:
        xy, vis = annotations.get(stem, (np.full((count, 2), np.nan), np.zeros(count, bool)))
        pixels.append(points_to_json(xy))
        visible.append([bool(v) for v in vis])
    initial = min(stems.index(s) for s in annotations)
    names = list(badja.JOINTS.values())
    facing_right = faces_right(annotations[stems[initial]][0], names)
    mask0 = cv2.imread(str(masks[initial]), cv2.IMREAD_GRAYSCALE) > 127
    frame = subject_frame(camera, mask0, facing_right)

    meta = {
        "name": f"davis:{sequence}", "width": width, "height": height, "fps": FPS,
        "frames": stems, "images": [str(p) for p in images], "masks": [str(p) for p in masks],
        "camera": {"fixed": True, "intrinsics": intrinsics_to_json(intrinsics),
                   "camera_to_world": matrix_to_json(CAMERA_TO_WORLD)},
        "subject_frame": matrix_to_json(frame.matrix),
        "reference": {"kind": "default_dog", "path": None, "action": None},
        "joints": {"names": names, "pixels": pixels, "visible": visible,
                   "annotated": [stems.index(s) for s in sorted(annotations) if s in stems]},
        "joints_3d": None, "angles": None,
        "initial_frame": initial,
    }
    write_meta(out_dir, meta)
    return Path(out_dir)
