"""Components from bone names and the hierarchy: CMU's ASF, and real glTF rigs imported by Blender."""

import numpy as np
import pytest

from conftest import data_path
from contour_mocap.core import components as C
from contour_mocap.core.asf import read_asf


def _by_component(names, components):
    return {C.COMPONENT_NAMES[c] if c >= 0 else "none": sorted(n for n, k in zip(names, components) if k == c)
            for c in range(-1, 7)}


def test_cmu_subject_01():
    asf = read_asf(data_path("acclaim_asf_amc", "cmu_subject01", "01.asf"))
    names = ["root"] + [bone.name for bone in asf.bones]
    parents = [-1] + [names.index(asf.parent_of(bone.name)) for bone in asf.bones]
    groups = _by_component(names, C.assign_components(names, parents))
    assert groups["head"] == ["head", "lowerneck", "upperneck"]
    assert groups["torso"] == ["lowerback", "root", "thorax", "upperback"]
    # the arms branch off the thorax (the chest end of the spine): forelegs; the legs off the root
    assert groups["left foreleg"] == sorted(["lclavicle", "lhumerus", "lradius", "lwrist", "lhand", "lfingers", "lthumb"])
    assert groups["right foreleg"] == sorted(["rclavicle", "rhumerus", "rradius", "rwrist", "rhand", "rfingers", "rthumb"])
    assert groups["left hind leg"] == sorted(["lhipjoint", "lfemur", "ltibia", "lfoot", "ltoes"])
    assert groups["right hind leg"] == sorted(["rhipjoint", "rfemur", "rtibia", "rfoot", "rtoes"])
    assert groups["tail"] == [] and groups["none"] == []


def test_sides_need_a_partner_for_one_letter_prefixes():
    sides = C.bone_sides(["lowerback", "lfemur", "rfemur", "Ear1.L", "BackLeg.R", "b_LeftLeg01_015", "root"])
    assert sides.tolist() == [C.CENTRE, C.LEFT, C.RIGHT, C.LEFT, C.RIGHT, C.LEFT, C.CENTRE]


def test_overrides_win():
    names = ["root", "spine", "head", "tail"]
    parents = [-1, 0, 1, 0]
    components = C.assign_components(names, parents, overrides={"tail": C.NO_COMPONENT, "spine": C.HEAD})
    assert components.tolist() == [C.TORSO, C.HEAD, C.HEAD, C.NO_COMPONENT]


def _rig_components(bpy, parts):
    from contour_mocap.core.skeleton import joint_positions
    from contour_mocap.operators import rig_bridge

    bpy.ops.import_scene.gltf(filepath=str(data_path(*parts)))
    armature = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    skeleton = rig_bridge.skeleton_from_armature(armature)
    skin = rig_bridge.skin_weights(rig_bridge.skinned_meshes(armature)[0], skeleton.names)
    weighted = np.zeros(len(skeleton), bool)
    weighted[skin.joints[skin.weights > 0]] = True
    heads, tails = joint_positions(skeleton, skeleton.rest)
    components = C.assign_components(skeleton.names, skeleton.parents, deform=skeleton.deform, weighted=weighted,
                                     heads=heads, tails=tails)
    return _by_component(skeleton.names, components)


def test_quaternius_husky(blender):
    groups = _rig_components(blender, ("quaternius_animated_animals", "Husky.glb"))
    assert groups["torso"] == ["Back", "Torso", "Torso2", "Torso3"]
    assert groups["head"] == sorted(["Neck1", "Neck2", "Neck3", "Head"] + [f"Ear{i}.{s}" for i in range(1, 5) for s in "LR"])
    assert groups["tail"] == [f"Tail{i}" for i in range(1, 7)]
    # FrontShoulder hangs off Torso2 (chest end), BackShoulder off Back (pelvis end); the IK paw
    # bones are roots of their own and join the leg they sit on
    assert groups["left foreleg"] == sorted(["FrontShoulder.L", "FrontUpperLeg.L", "FrontLowerLeg.L", "IKFrontLeg.L", "FF.L"])
    assert groups["right hind leg"] == sorted(["BackShoulder.R", "BackLeg.R", "BackUpperLeg.R", "BackLowerLeg.R",
                                               "IKBackLeg.R", "FFB.R"])
    # the pole targets and the root move no skin
    assert groups["none"] == sorted(["Body", "PoleTarget.L", "PoleTarget.R", "PoleTargetBack.L", "PoleTargetBack.R"])


def test_gltf_fox(blender):
    groups = _rig_components(blender, ("gltf_fox_khronos", "Fox.glb"))
    assert groups["torso"] == ["b_Hip_01", "b_Spine01_02", "b_Spine02_03"]
    assert groups["head"] == ["b_Head_05", "b_Neck_04"]
    assert groups["left foreleg"] == ["b_LeftForeArm_010", "b_LeftHand_011", "b_LeftUpperArm_09"]
    assert groups["right hind leg"] == ["b_RightFoot01_021", "b_RightFoot02_022", "b_RightLeg01_019", "b_RightLeg02_020"]
    assert groups["tail"] == ["b_Tail01_012", "b_Tail02_013", "b_Tail03_014"]
    assert groups["none"] == ["_rootJoint", "b_Root_00"]


@pytest.mark.parametrize("rig", ["Horse.glb", "ShibaInu.glb"])
def test_other_quaternius_rigs_have_all_seven(blender, rig):
    groups = _rig_components(blender, ("quaternius_animated_animals", rig))
    for name in C.COMPONENT_NAMES:
        assert groups[name], name
    assert "Head" in groups["head"] and "FrontUpperLeg.L" in groups["left foreleg"] and "BackLeg.R" in groups["right hind leg"]
