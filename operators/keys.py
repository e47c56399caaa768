"""Writing pose keys in bulk through Blender 5.0's layered-action API (slot + channelbag).

`fcurve.keyframe_points.add(n)` + `foreach_set("co", ...)` is far faster than keyframe_insert per
key, which matters when a whole clip's tracked poses are written at once.
"""

import bpy
import numpy as np
from bpy_extras import anim_utils

from ..core.rotations import matrix_to_euler, matrix_to_quaternion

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


def pose_channels(armature_object, skeleton, basis):
    """Per bone (bone index, data_path, values (F, n)): rotation in each pose bone's rotation mode,
    continuous over time, plus location for bones that translate; from basis (F, J, 4, 4)."""
    channels = []
    for j, name in enumerate(skeleton.names):
        pose_bone = armature_object.pose.bones[name]
        linear = basis[:, j, :3, :3]
        rotation = linear / np.linalg.norm(linear, axis=1, keepdims=True)
        prefix = f'pose.bones["{name}"]'
        if pose_bone.rotation_mode == "QUATERNION":
            quaternions = matrix_to_quaternion(rotation)
            flips = np.cumprod(np.where(np.sum(quaternions[1:] * quaternions[:-1], axis=1) < 0, -1.0, 1.0))
            quaternions[1:] *= flips[:, None]
            channels.append((j, f"{prefix}.rotation_quaternion", quaternions))
        elif pose_bone.rotation_mode == "AXIS_ANGLE":
            continue
        else:
            channels.append((j, f"{prefix}.rotation_euler", np.unwrap(matrix_to_euler(rotation, pose_bone.rotation_mode), axis=0)))
        if not all(pose_bone.lock_location) or pose_bone.parent is None:
            channels.append((j, f"{prefix}.location", basis[:, j, :3, 3]))
    return channels


def write_pose_keys(armature_object, skeleton, frames, basis, action_name):
    """Key the pose `basis` (F, J, 4, 4) of every bone on `frames` (rotation, and location where
    the bone translates); returns the channelbag."""
    channelbag = ensure_channelbag(armature_object, action_name)
    for bone, path, values in pose_channels(armature_object, skeleton, basis):
        for axis in range(values.shape[1]):
            set_curve(channelbag, path, axis, skeleton.names[bone], frames, values[:, axis])
    return channelbag
