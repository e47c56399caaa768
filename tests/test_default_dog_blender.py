"""The default dog in Blender: Add Default Dog builds a reference model from the shipped files,
and Blender skins it exactly as the core does."""

import numpy as np

from contour_mocap.core import components as C
from contour_mocap.core.skeleton import forward_kinematics
from contour_mocap.core.skinning import linear_blend_skinning, skinning_matrices


def test_add_default_dog_makes_a_reference_model(blender):
    from contour_mocap.operators import rig_bridge

    bpy = blender
    assert bpy.ops.contour_mocap.add_default_dog() == {"FINISHED"}
    armature = bpy.context.active_object
    model = rig_bridge.reference_from_armature(armature)
    assert len(model.vertices) > 2000 and len(model.skeleton) > 30
    for component in range(7):
        assert (model.components == component).sum() >= 3, C.COMPONENT_NAMES[component]
    for name in ("pelvis", "sacrum"):
        assert model.skeleton.locked[model.skeleton.index(name)]

    # pose some legs and the neck, then compare Blender's skin with the core's (limits muted:
    # the random pose may leave them, and the core reads the unclamped basis)
    for pose_bone in armature.pose.bones:
        for constraint in pose_bone.constraints:
            constraint.mute = True
    rng = np.random.default_rng(4)
    for name in ("lfemur", "rhumerus", "lowerneck", "tail2", "ltibia"):
        pose_bone = armature.pose.bones[name]
        pose_bone.rotation_euler = rng.uniform(-0.5, 0.5, 3)
    armature.pose.bones["root"].location = (0.1, 0.05, -0.2)
    bpy.context.view_layer.update()
    skeleton = model.skeleton
    world = forward_kinematics(skeleton, rig_bridge.pose_basis(armature, skeleton))
    mesh = armature.contour_mocap_rig.mesh
    core = linear_blend_skinning(model.vertices, model.skin, skinning_matrices(skeleton, world), skeleton.deform)
    expected = rig_bridge.evaluated_vertices(mesh, bpy.context.evaluated_depsgraph_get(),
                                             rig_bridge.mesh_to_armature(mesh, armature))
    assert np.abs(core - model.vertices).max() > 0.05
    assert np.abs(core - expected).max() < 1e-4 * np.ptp(expected, axis=0).max()
