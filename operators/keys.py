"""Writing pose keys in bulk through Blender 5.0's layered-action API (slot + channelbag).

`fcurve.keyframe_points.add(n)` + `foreach_set("co", ...)` is far faster than keyframe_insert per
key, which matters when a whole clip's tracked poses are written at once.
"""

import bpy
import numpy as np
from bpy_extras import anim_utils

_INTERPOLATION = {item.identifier: item.value for item in bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items}


def ensure_channelbag(obj, action_name):
    """The channelbag of the object's action, creating action, slot and assignment as needed."""
    animation = obj.animation_data or obj.animation_data_create()
    action = animation.action
    if action is None:
        action = bpy.data.actions.new(action_name)
        animation.action = action
    slot = animation.action_slot
    if slot is None:
        slot = action.slots.new(obj.id_type, obj.name)
        animation.action_slot = slot
    return anim_utils.action_ensure_channelbag_for_slot(action, slot)


def set_curve(channelbag, data_path, index, group, frames, values, interpolation="LINEAR"):
    """Replace the keys of one F-curve at `frames` with `values`, keeping keys at other frames."""
    curve = channelbag.fcurves.find(data_path, index=index)
    if curve is None:
        curve = channelbag.fcurves.new(data_path, index=index, group_name=group)
    frames = np.asarray(frames, np.float64)
    values = np.asarray(values, np.float64)
    existing = np.empty(len(curve.keyframe_points) * 2)
    curve.keyframe_points.foreach_get("co", existing)
    existing = existing.reshape(-1, 2)
    keep = existing[~np.isin(existing[:, 0], frames)]
    merged = np.vstack([keep, np.column_stack([frames, values])])
    merged = merged[np.argsort(merged[:, 0], kind="stable")]
    curve.keyframe_points.clear()
    curve.keyframe_points.add(len(merged))
    curve.keyframe_points.foreach_set("co", merged.ravel())
    mode = _INTERPOLATION[interpolation]
    curve.keyframe_points.foreach_set("interpolation", np.full(len(merged), mode, np.int32))
    curve.update()
    return curve


def write_pose_keys(armature_object, frames, skeleton, rotations, locations=None, action_name=None):
    """Key every bone of `skeleton` on `frames`.

    `rotations[j]` is bone j's (F, 3) Euler angles or (F, 4) quaternions (w, x, y, z), as its pose
    bone's rotation_mode says; `locations` (F, J, 3) keys `location` of the bones whose pose
    bones can move (location not locked), or is None.
    """
    channelbag = ensure_channelbag(armature_object, action_name or f"{armature_object.name}Action")
    pose_bones = armature_object.pose.bones
    for j, name in enumerate(skeleton.names):
        pose_bone = pose_bones[name]
        quaternion = pose_bone.rotation_mode == "QUATERNION"
        path = f'pose.bones["{name}"].rotation_{"quaternion" if quaternion else "euler"}'
        for axis in range(4 if quaternion else 3):
            set_curve(channelbag, path, axis, name, frames, rotations[j][:, axis])
        if locations is not None and not all(pose_bone.lock_location):
            for axis in range(3):
                set_curve(channelbag, f'pose.bones["{name}"].location', axis, name, frames, locations[:, j, axis])
    return channelbag
