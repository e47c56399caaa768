"""The on-disk dataset contract every benchmark dataset follows (docs/benchmarks.md "Datasets").

A dataset is a folder with `dataset.json`; images and masks are listed in it by path (relative
to the folder, or absolute for footage read in place such as DAVIS). Writers build the dict and
call `write_meta`; readers call `Dataset.open(folder)` and get arrays and core camera types.
"""

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from contour_mocap.core.camera import Distortion, FrameCamera, Intrinsics
from contour_mocap.core.errors import InputError
from contour_mocap.core.subject_frame import SubjectFrame

META = "dataset.json"
VERSION = 6   # of the builders' output: a cached dataset of another version is rebuilt


def intrinsics_to_json(intrinsics):
    d = intrinsics.distortion
    return {"width": intrinsics.width, "height": intrinsics.height, "focal": intrinsics.focal,
            "cx": intrinsics.cx, "cy": intrinsics.cy, "pixel_aspect": intrinsics.pixel_aspect,
            "distortion": {"model": d.model, "k1": d.k1, "k2": d.k2, "k3": d.k3, "k4": d.k4,
                           "p1": d.p1, "p2": d.p2}}


def intrinsics_from_json(data):
    fields = dict(data)
    distortion = Distortion(**fields.pop("distortion", {}))
    return Intrinsics(int(fields["width"]), int(fields["height"]), float(fields["focal"]),
                      float(fields["cx"]), float(fields["cy"]), float(fields.get("pixel_aspect", 1.0)),
                      distortion)


def matrix_to_json(matrix):
    return [[float(v) for v in row] for row in np.asarray(matrix, dtype=float)]


def points_to_json(points):
    """(J, 2|3) array -> list of [x, y(, z)], None where a value is NaN."""
    p = np.asarray(points, dtype=float)
    return [[float(v) for v in row] if np.all(np.isfinite(row)) else None for row in p]


def points_from_json(rows, dims):
    """Inverse of `points_to_json` for a list of frames: (F, J, dims) with NaN for None."""
    out = np.full((len(rows), len(rows[0]) if rows else 0, dims), np.nan)
    for f, frame in enumerate(rows):
        for j, value in enumerate(frame):
            if value is not None:
                out[f, j] = value
    return out


def write_meta(folder, meta):
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / (META + ".tmp")
    tmp.write_text(json.dumps({**meta, "version": VERSION}, indent=1) + "\n")
    tmp.replace(folder / META)  # last, so a folder with dataset.json is complete


@dataclass
class Dataset:
    """A dataset folder opened for reading."""

    root: Path
    meta: dict

    @classmethod
    def open(cls, folder):
        path = Path(folder) / META
        if not path.is_file():
            raise InputError(f"{folder}: not a dataset (no {META})")
        return cls(Path(folder), json.loads(path.read_text()))

    @property
    def name(self):
        return self.meta["name"]

    def __len__(self):
        return len(self.meta["frames"])

    @property
    def size(self):
        return int(self.meta["width"]), int(self.meta["height"])

    @property
    def initial_frame(self):
        return int(self.meta["initial_frame"])

    def _path(self, value):
        p = Path(value)
        return p if p.is_absolute() else self.root / p

    def image_path(self, index):
        return self._path(self.meta["images"][index])

    def mask_path(self, index):
        return self._path(self.meta["masks"][index])

    def read_image(self, index):
        return cv2.imread(str(self.image_path(index)), cv2.IMREAD_COLOR)

    def read_mask(self, index):
        """Ground-truth mask of one frame, bool (H, W)."""
        mask = cv2.imread(str(self.mask_path(index)), cv2.IMREAD_GRAYSCALE)
        if mask is None:
            raise InputError(f"cannot read mask {self.mask_path(index)}")
        return mask > 127

    def cameras(self):
        """One core FrameCamera per frame."""
        cam = self.meta["camera"]
        intrinsics = intrinsics_from_json(cam["intrinsics"])
        if cam["fixed"]:
            matrices = [cam["camera_to_world"]] * len(self)
        else:
            matrices = cam["camera_to_world"]
        return [FrameCamera(intrinsics, np.asarray(m, dtype=float)) for m in matrices]

    def subject_frame(self):
        m = self.meta.get("subject_frame")
        return None if m is None else SubjectFrame.from_matrix(m)

    @property
    def joint_names(self):
        return list(self.meta["joints"]["names"])

    def joints_2d(self):
        """((F, J, 2) pixels with NaN where not annotated, (F, J) bool visible)."""
        joints = self.meta["joints"]
        pixels = points_from_json(joints["pixels"], 2)
        return pixels, np.asarray(joints["visible"], dtype=bool).reshape(pixels.shape[:2])

    def joints_3d(self):
        """(F, J, 3) world metres (synthetic datasets only, else None)."""
        rows = self.meta.get("joints_3d")
        return None if rows is None else points_from_json(rows, 3)

    def angles(self):
        """(bone names, (F, B) in-plane angles in radians, NaN where undefined), or None."""
        angles = self.meta.get("angles")
        if angles is None:
            return None
        values = np.array([[np.nan if v is None else v for v in row] for row in angles["values"]], dtype=float)
        return list(angles["names"]), values.reshape(len(self), len(angles["names"]))
