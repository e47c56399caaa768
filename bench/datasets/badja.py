"""BADJA joint annotations for DAVIS sequences, scaled to the 480p frames.

BADJA stores [row, col] in the 1920x1080 Full-Resolution frames with [0, 0] for a joint that
was not annotated; rows scale by 480/1080 and columns by 854/1920 (../shared/data/*/SOURCE.md).
Only the 20 "annotated classes" of BADJA's joint catalog are kept, in catalog order.
"""

import json
from pathlib import Path

import numpy as np

# index in BADJA's 37-joint list -> name from its joint catalog ("upper" = fore legs)
JOINTS = {
    8: "upper_right_1", 9: "upper_right_2", 10: "upper_right_3",
    12: "upper_left_1", 13: "upper_left_2", 14: "upper_left_3",
    15: "neck_lower",
    18: "lower_right_1", 19: "lower_right_2", 20: "lower_right_3",
    22: "lower_left_1", 23: "lower_left_2", 24: "lower_left_3",
    25: "tail_0", 28: "tail_3", 31: "tail_6",
    32: "jaw", 33: "nose", 35: "right_ear", 36: "left_ear",
}
FULL_SIZE = (1920, 1080)


def annotation_file(data_root, sequence):
    return Path(data_root) / "badja_joint_annotations" / "joint_annotations" / f"{sequence}.json"


def load(data_root, sequence, width, height):
    """{frame stem: ((20, 2) x, y pixels at width x height with NaN if unannotated, (20,) visible)}."""
    entries = json.loads(annotation_file(data_root, sequence).read_text())
    scale = np.array([width / FULL_SIZE[0], height / FULL_SIZE[1]])
    indices = list(JOINTS)
    out = {}
    for entry in entries:
        stem = Path(entry["image_path"]).stem
        row_col = np.asarray(entry["joints"], dtype=float)[indices]
        visible = np.asarray(entry["visibility"], dtype=bool)[indices]
        annotated = np.any(row_col != 0, axis=1)
        xy = (row_col[:, ::-1] + 0.5) * scale  # pixel indices -> centres (core/camera.py)
        xy[~annotated] = np.nan
        out[stem] = (xy, visible & annotated)
    return out
