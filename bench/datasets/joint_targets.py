"""Which point of the reference rig each dataset joint is: {joint name: (bone, "head"|"tail")}.

Synthetic datasets name their joints after the filmed rig's own bones (`<bone>:head`), so with
that rig as the reference the answer is in dataset.json. DAVIS joints are BADJA's; the rig's
file in bench/correspondences/ maps them (docs/benchmarks.md "Joint correspondences").
"""

import json
from pathlib import Path

from contour_mocap.core.errors import InputError

from . import badja

CORRESPONDENCES = Path(__file__).resolve().parent.parent / "correspondences"


def rig_key(reference):
    """'default_dog' or the lower-case stem of a rig file ('Husky.glb' -> 'husky')."""
    if reference in (None, "default_dog"):
        return "default_dog"
    return Path(reference).stem.lower()


def badja_correspondences(rig):
    path = CORRESPONDENCES / f"{rig}.json"
    if not path.is_file():
        raise InputError(f"no BADJA joint correspondences for rig {rig!r} (expected {path})")
    table = json.loads(path.read_text())["badja"]
    return {badja.JOINTS[int(index)]: (entry["bone"], entry["end"]) for index, entry in table.items()}


def joint_targets(dataset, reference):
    """Map the dataset's joint names to bone ends of `reference` ('default_dog' or a rig path).
    Joints the rig has no counterpart for are left out (they count as misses in PCK)."""
    joints = dataset.meta["joints"]
    if "bones" in joints:
        own = dataset.meta["reference"]
        same = rig_key(own.get("path") or own["kind"]) == rig_key(reference)
        if not same:
            raise InputError(f"{dataset.name}: no joint correspondences between its rig and {reference!r}")
        return {name: tuple(bone) for name, bone in zip(joints["names"], joints["bones"])}
    return badja_correspondences(rig_key(reference))
