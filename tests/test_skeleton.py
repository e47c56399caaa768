"""Core skeleton rules on their own: symmetric pairs from names, symmetric scaling, hierarchy order."""

import numpy as np
import pytest

from contour_mocap.core.errors import InputError
from contour_mocap.core.skeleton import Skeleton, detect_mirrors, locked_by_name, set_bone_scale


def _pairs(names):
    mirror = detect_mirrors(names)
    return {(names[i], names[j]) for i, j in enumerate(mirror) if j > i}


@pytest.mark.parametrize("names,expected", [
    (["root", "lowerback", "lfemur", "rfemur", "lhipjoint", "rhipjoint", "rtoes"],
     {("lfemur", "rfemur"), ("lhipjoint", "rhipjoint")}),
    (["Body", "FrontUpperLeg.L", "FrontUpperLeg.R", "Ear1.L", "Ear1.R", "Tail1"],
     {("FrontUpperLeg.L", "FrontUpperLeg.R"), ("Ear1.L", "Ear1.R")}),
    (["b_Hip_01", "b_LeftLeg01_015", "b_RightLeg01_019", "b_LeftHand_011", "b_RightHand_08"],
     {("b_LeftLeg01_015", "b_RightLeg01_019"), ("b_LeftHand_011", "b_RightHand_08")}),
    (["LeftHipJoint_dum", "RightHipJoint_dum", "leg_l", "leg_r", "L_arm", "R_arm", "root"],
     {("LeftHipJoint_dum", "RightHipJoint_dum"), ("leg_l", "leg_r"), ("L_arm", "R_arm")}),
])
def test_symmetric_pairs_from_names(names, expected):
    assert _pairs(names) == expected


def test_scaling_one_bone_scales_its_mirror():
    names = ["root", "lfemur", "rfemur"]
    skeleton = Skeleton(names, [-1, 0, 0], np.tile(np.eye(4), (3, 1, 1)), np.ones(3))
    scales = set_bone_scale(skeleton, np.ones(3), skeleton.index("rfemur"), 1.3)
    assert scales.tolist() == [1.0, 1.3, 1.3]


def test_locked_bones_by_name():
    assert locked_by_name(["pelvis", "Sacrum", "lfemur", "thorax"]).tolist() == [True, True, False, False]


def test_hierarchy_cycle_is_an_input_error():
    with pytest.raises(InputError, match="cycle"):
        Skeleton(["a", "b"], [1, 0], np.tile(np.eye(4), (2, 1, 1)), np.ones(2))


def test_levels_put_parents_before_children():
    parents = [2, 0, -1, 1]
    skeleton = Skeleton(list("abcd"), parents, np.tile(np.eye(4), (4, 1, 1)), np.ones(4))
    order = np.concatenate(skeleton.levels)
    position = {bone: k for k, bone in enumerate(order)}
    assert all(position[p] < position[c] for c, p in enumerate(parents) if p >= 0)
