"""Blender is the oracle for kinematics and skinning: core forward kinematics and linear blend
skinning of real glTF rigs, posed by their own Walk actions, equal Blender's evaluated pose and mesh."""

import numpy as np
import pytest

from conftest import data_path
from contour_mocap.core.skeleton import forward_kinematics, joint_positions
from contour_mocap.core.skinning import linear_blend_skinning, skinning_matrices

RIGS = [
    (("quaternius_animated_animals", "Husky.glb"), "Walk"),
    (("gltf_fox_khronos", "Fox.glb"), "Walk"),
]


def _import_rig(bpy, parts, action_name):
    from contour_mocap.operators import rig_bridge

    bpy.ops.import_scene.gltf(filepath=str(data_path(*parts)))
    armature = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    rig_bridge.play_action(armature, action_name)
    return armature, rig_bridge


@pytest.mark.parametrize("parts,action_name", RIGS, ids=["husky", "fox"])
def test_core_skinning_equals_blender(blender, parts, action_name):
    bpy = blender
    armature, bridge = _import_rig(bpy, parts, action_name)
    skeleton = bridge.skeleton_from_armature(armature)
    meshes = bridge.skinned_meshes(armature)
    assert meshes, "the rig should have a skinned mesh"
    start, end = (int(v) for v in bpy.data.actions[action_name].frame_range)
    frames = np.unique(np.linspace(start, end, 6).astype(int))
    for frame in frames:
        bpy.context.scene.frame_set(int(frame))
        depsgraph = bpy.context.evaluated_depsgraph_get()
        world = forward_kinematics(skeleton, bridge.pose_basis(armature, skeleton))
        heads, tails = joint_positions(skeleton, world)
        blender_heads = np.array([armature.pose.bones[n].head for n in skeleton.names])
        blender_tails = np.array([armature.pose.bones[n].tail for n in skeleton.names])
        size = np.ptp(np.vstack([heads, tails]), axis=0).max()
        assert np.abs(heads - blender_heads).max() < 1e-4 * size
        assert np.abs(tails - blender_tails).max() < 1e-4 * size
        # the pose must actually differ from rest, or the comparison proves nothing
        rest_heads = skeleton.rest[:, :3, 3]
        assert np.abs(heads - rest_heads).max() > 1e-2 * size
        matrices = skinning_matrices(skeleton, world)
        for mesh_object in meshes:
            to_armature = bridge.mesh_to_armature(mesh_object, armature)
            rest = bridge.mesh_vertices(mesh_object.data, to_armature)
            weights = bridge.skin_weights(mesh_object, skeleton.names)
            core = linear_blend_skinning(rest, weights, matrices, deform=skeleton.deform)
            expected = bridge.evaluated_vertices(mesh_object, depsgraph, to_armature)
            model_size = np.ptp(expected, axis=0).max()
            assert np.abs(core - expected).max() < 1e-4 * model_size, f"frame {frame}"
