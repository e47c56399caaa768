"""Which point of the reference rig each dataset joint is: {joint name: (bone, "head"|"tail")}.

Synthetic datasets name their joints after the filmed rig's own bones (`<bone>:head`), so with
that rig as the reference the answer is in dataset.json; they also film the rig's BADJA points
under BADJA's names. DAVIS joints are BADJA's. A rig's file in bench/correspondences/ maps BADJA
names to its bones, so any rig with one can be scored on DAVIS and on another rig's footage
(docs/benchmarks.md "Joint correspondences").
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


def _own_rig(dataset, reference):
    own = dataset.meta["reference"]
    return rig_key(own.get("path") or own["kind"]) == rig_key(reference)


def scored_joints(dataset, reference):
    """The dataset joints PCK counts for `reference`: every joint of a DAVIS set; on a synthetic
    set, the rig's own joints when tracked with that rig, else its BADJA-named ones."""
    sets = dataset.meta["joints"].get("sets")
    if sets is None:
        return dataset.joint_names
    return list(sets["rig"] if _own_rig(dataset, reference) else sets["badja"])


def joint_targets(dataset, reference):
    """Map the scored dataset joints to bone ends of `reference` ('default_dog' or a rig path).
    Joints the rig has no counterpart for are left out (they count as misses in PCK)."""
    joints = dataset.meta["joints"]
    scored = set(scored_joints(dataset, reference))
    if "sets" in joints and _own_rig(dataset, reference):
        return {name: tuple(bone) for name, bone in zip(joints["names"], joints["bones"]) if name in scored}
    table = badja_correspondences(rig_key(reference))
    return {name: target for name, target in table.items() if name in scored}
