"""Acclaim skeletons and motions as Blender armatures and keys (the loader layer behind the
import/export operators, callable without an operator, as io_anim_bvh's `load` is).

The ASF facts Blender has no place for (axis frames, dof lists, units, root order) are kept as
custom properties on the armature and its bones, so they survive a .blend saved and reopened in a
Blender without this extension, and export writes back what was imported.
"""

import json
import math

import bpy
import numpy as np
from mathutils import Matrix

from ..core.asf import AsfBone, AsfRoot, AsfSkeleton
from ..core.asf_rig import ROOT, asf_rig
from ..core.errors import InputError
from .rig_bridge import pose_basis

ASF_PROPERTY = "contour_mocap_asf"   # JSON on the armature data: header facts of the ASF
BONE_PROPERTY = "contour_mocap_asf_bone"   # JSON on each bone: axis, dof, limits, file length
Y_UP_TO_Z_UP = Matrix.Rotation(math.pi / 2, 4, "X")


def _header_json(asf, metres_per_unit):
    return json.dumps({
        "name": asf.name, "version": asf.version, "units": asf.units,
        "documentation": asf.documentation, "metres_per_unit": metres_per_unit,
        "root": {"order": list(asf.root.order), "axis": asf.root.axis,
                 "position": list(map(float, asf.root.position)),
                 "orientation": list(map(float, asf.root.orientation))},
    })


def _bone_json(bone):
    return json.dumps({
        "id": bone.id, "axis": list(map(float, bone.axis)), "axis_order": bone.axis_order,
        "dof": list(bone.dof), "limits": [list(pair) for pair in bone.limits],
        "length": float(bone.length), "direction": list(map(float, bone.direction)),
    }, allow_nan=True)


def create_armature(context, asf, metres_per_unit=None, name=None):
    """A new armature object for `asf`, Y-up file space turned Z-up, linked to the active collection."""
    rig = asf_rig(asf, metres_per_unit)
    skeleton = rig.skeleton
    data = bpy.data.armatures.new(name or asf.name or "ASF")
    obj = bpy.data.objects.new(data.name, data)
    obj.matrix_world = Y_UP_TO_Z_UP
    context.collection.objects.link(obj)
    previous_active = context.view_layer.objects.active
    context.view_layer.objects.active = obj
    previous_mode = context.mode
    try:
        bpy.ops.object.mode_set(mode="EDIT")
        edit_bones = data.edit_bones
        for i, bone_name in enumerate(skeleton.names):
            edit_bone = edit_bones.new(bone_name)
            edit_bone.head = (0.0, 0.0, 0.0)
            edit_bone.tail = (0.0, float(skeleton.lengths[i]), 0.0)
            edit_bone.matrix = Matrix(skeleton.rest[i].tolist())
            if skeleton.parents[i] >= 0:
                edit_bone.parent = edit_bones[skeleton.names[skeleton.parents[i]]]
        bpy.ops.object.mode_set(mode="OBJECT")
    except Exception:
        bpy.data.objects.remove(obj)
        bpy.data.armatures.remove(data)
        context.view_layer.objects.active = previous_active
        raise
    data[ASF_PROPERTY] = _header_json(asf, rig.metres_per_unit)
    asf_bones = {bone.name: bone for bone in asf.bones}
    for i, bone_name in enumerate(skeleton.names):
        pose_bone = obj.pose.bones[bone_name]
        bone_channels = rig.channels[i]
        pose_bone.rotation_mode = bone_channels.euler_order
        if bone_name in asf_bones:
            data.bones[bone_name][BONE_PROPERTY] = _bone_json(asf_bones[bone_name])
        if bone_channels.permutation is not None:
            pose_bone.lock_rotation = [not free for free in skeleton.free_axes[i]]
            finite = np.isfinite(skeleton.limits[i]).all(axis=1) & skeleton.free_axes[i]
            if finite.any():
                constraint = pose_bone.constraints.new("LIMIT_ROTATION")
                constraint.owner_space = "LOCAL"
                constraint.euler_order = bone_channels.euler_order
                for axis, letter in enumerate("xyz"):
                    if finite[axis]:
                        setattr(constraint, f"use_limit_{letter}", True)
                        setattr(constraint, f"min_{letter}", float(skeleton.limits[i, axis, 0]))
                        setattr(constraint, f"max_{letter}", float(skeleton.limits[i, axis, 1]))
        elif not bone_channels.rotation_dof:
            pose_bone.lock_rotation = (True, True, True)
            pose_bone.lock_rotation_w = True
        has_translation = bool(bone_channels.translation_columns)
        pose_bone.lock_location = (not has_translation,) * 3
    return obj, rig


def rig_of_armature(armature_object):
    """The AsfRig of an armature imported from an ASF (custom properties), or an InputError."""
    asf = asf_of_armature(armature_object)
    metres = json.loads(armature_object.data[ASF_PROPERTY])["metres_per_unit"]
    return asf_rig(asf, metres)


def asf_of_armature(armature_object):
    """The AsfSkeleton an armature was imported from, with bone geometry read from the armature."""
    data = armature_object.data
    if ASF_PROPERTY not in data:
        raise InputError(
            f"armature {armature_object.name!r} was not imported from an ASF skeleton; "
            "export it with Blender's BVH, FBX or glTF exporters instead"
        )
    header = json.loads(data[ASF_PROPERTY])
    metres = header["metres_per_unit"]
    bones, hierarchy = [], {}
    for bone in data.bones:
        if bone.name == ROOT:
            continue
        if BONE_PROPERTY not in bone:
            raise InputError(f"bone {bone.name!r} was added after the ASF import; ASF export cannot place it")
        facts = json.loads(bone[BONE_PROPERTY])
        parent = bone.parent.name if bone.parent else ROOT
        hierarchy.setdefault(parent, []).append(bone.name)
        rest = np.array(bone.matrix_local)
        length = 0.0 if facts["length"] == 0 else bone.length / metres
        bones.append(AsfBone(
            name=bone.name, id=facts["id"], direction=rest[:3, 1] / np.linalg.norm(rest[:3, 1]),
            length=length, axis=np.array(facts["axis"]), axis_order=facts["axis_order"],
            dof=tuple(facts["dof"]), limits=[tuple(pair) for pair in facts["limits"]],
        ))
    root = header["root"]
    return AsfSkeleton(
        name=header["name"], version=header["version"], units=header["units"],
        documentation=header["documentation"],
        root=AsfRoot(order=tuple(root["order"]), axis=root["axis"],
                     position=np.array(root["position"]), orientation=np.array(root["orientation"])),
        bones=bones, hierarchy=hierarchy,
    )


def sampled_basis(context, armature_object, skeleton, frames):
    """The evaluated pose basis (F, J, 4, 4) of the armature at each frame."""
    scene = context.scene
    current = scene.frame_current
    try:
        result = []
        for frame in frames:
            scene.frame_set(int(frame))
            result.append(pose_basis(armature_object, skeleton))
        return np.stack(result)
    finally:
        scene.frame_set(current)

