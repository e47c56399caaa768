"""Make Reference Model on real rigs: components, locked bones and symmetric pairs filled in, and
the model the tracker reads back carries the artist's edits."""

import numpy as np
import pytest

from conftest import data_path
from contour_mocap.core import components as C

RIGS = {
    "husky": ("quaternius_animated_animals", "Husky.glb"),
    "fox": ("gltf_fox_khronos", "Fox.glb"),
    "horse": ("quaternius_animated_animals", "Horse.glb"),
}


def _import_active_armature(bpy, parts):
    if parts[-1].endswith(".fbx"):
        bpy.ops.import_scene.fbx(filepath=str(data_path(*parts)))
    else:
        bpy.ops.import_scene.gltf(filepath=str(data_path(*parts)))
    armature = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    bpy.context.view_layer.objects.active = armature
    return armature


@pytest.mark.parametrize("rig", list(RIGS) + ["husky_fbx"])
def test_make_reference_model_fills_components_and_pairs(blender, rig):
    from contour_mocap.operators import rig_bridge

    parts = ("quaternius_animated_animals", "Husky.fbx") if rig == "husky_fbx" else RIGS[rig]
    armature = _import_active_armature(blender, parts)
    assert blender.ops.contour_mocap.make_reference_model() == {"FINISHED"}
    model = rig_bridge.reference_from_armature(armature)
    for leg in C.LEGS:
        assert (model.components == leg).sum() >= 2, C.COMPONENT_NAMES[leg]
    assert (model.components == C.HEAD).any() and (model.components == C.TORSO).any()
    assert (model.components == C.TAIL).any()
    names = model.skeleton.names
    # every left-leg bone has a right partner in the mirrored component
    for left, right in ((C.LEFT_FORELEG, C.RIGHT_FORELEG), (C.LEFT_HIND_LEG, C.RIGHT_HIND_LEG)):
        for bone in np.flatnonzero(model.components == left):
            partner = model.skeleton.mirror[bone]
            assert partner >= 0 and model.components[partner] == right, names[bone]
    # non-deforming helpers (IK targets, poles) are in no component
    assert all(model.components[i] == C.NO_COMPONENT for i, d in enumerate(model.skeleton.deform) if not d)


def test_artist_edits_reach_the_model(blender):
    from contour_mocap.operators import rig_bridge

    armature = _import_active_armature(blender, RIGS["husky"])
    blender.ops.contour_mocap.make_reference_model()
    settings = armature.data.bones["Body"].contour_mocap
    settings.locked = True
    armature.data.bones["Tail1"].contour_mocap.component = "NONE"
    model = rig_bridge.reference_from_armature(armature)
    assert model.skeleton.locked[model.skeleton.index("Body")]
    assert model.components[model.skeleton.index("Tail1")] == C.NO_COMPONENT


def test_rig_without_legs_is_refused_and_untouched(blender):
    armature = _import_active_armature(blender, RIGS["fox"])
    for bone in armature.data.bones:
        if "Leg" in bone.name or "Arm" in bone.name or "Hand" in bone.name or "Foot" in bone.name:
            bone.use_deform = False
    with pytest.raises(RuntimeError) as failure:
        blender.ops.contour_mocap.make_reference_model()
    assert "four legs" in str(failure.value)
    assert not armature.contour_mocap_rig.is_reference
    assert all(b.contour_mocap.component == "NONE" for b in armature.data.bones)


def test_armature_without_skin_is_refused(blender):
    blender.ops.contour_mocap.import_asf(filepath=str(data_path("acclaim_asf_amc", "cmu_subject01", "01.asf")))
    with pytest.raises(RuntimeError) as failure:
        blender.ops.contour_mocap.make_reference_model()
    assert "No mesh is skinned" in str(failure.value)
