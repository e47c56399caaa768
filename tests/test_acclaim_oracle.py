"""Blender is the oracle for Acclaim kinematics: ASF + AMC imported through the operators, Blender's
evaluated pose-bone heads and tails equal the core's forward kinematics, and both equal the plain
Acclaim formula (an independent route from the files to joint positions)."""

import numpy as np
import pytest

from conftest import data_path
from contour_mocap.core.amc import read_amc
from contour_mocap.core.asf import read_asf
from contour_mocap.core.asf_rig import acclaim_positions, amc_basis, asf_rig
from contour_mocap.core.skeleton import forward_kinematics, joint_positions

PAIRS = {
    "cmu01": ("cmu_subject01", "01.asf", "01_01.amc"),
    "endorphin": ("endorphin_naturalmotion", "skeleton.asf", "walking.amc"),
}
FRAMES = 60


def _first_frames(motion, count):
    from contour_mocap.core.amc import AmcMotion
    return AmcMotion(motion.frame_numbers[:count], {k: v[:count] for k, v in motion.channels.items()},
                     motion.angle_unit, motion.fully_specified, motion.comments)


@pytest.mark.parametrize("pair", PAIRS, ids=list(PAIRS))
def test_core_kinematics_match_the_acclaim_formula(pair):
    folder, asf_name, amc_name = PAIRS[pair]
    asf = read_asf(data_path("acclaim_asf_amc", folder, asf_name))
    motion = _first_frames(read_amc(data_path("acclaim_asf_amc", folder, amc_name), asf), FRAMES)
    rig = asf_rig(asf)
    heads, tails = joint_positions(rig.skeleton, forward_kinematics(rig.skeleton, amc_basis(rig, motion)))
    expected = acclaim_positions(asf, motion, rig.metres_per_unit)
    order = [rig.skeleton.names.index(bone.name) for bone in asf.bones]
    real = [k for k, bone in enumerate(asf.bones) if bone.length > 0]
    height = np.ptp(expected.reshape(-1, 3), axis=0).max()
    assert np.abs(tails[:, order][:, real] - expected[:, real]).max() < 1e-6 * height
    # the motion really moves the joints, so agreement is not trivial
    assert np.abs(expected - expected[:1]).max() > 0.05 * height


@pytest.mark.parametrize("pair", PAIRS, ids=list(PAIRS))
def test_blender_pose_equals_core_kinematics(blender, pair):
    bpy = blender
    folder, asf_name, amc_name = PAIRS[pair]
    asf_path = data_path("acclaim_asf_amc", folder, asf_name)
    amc_path = data_path("acclaim_asf_amc", folder, amc_name)
    assert bpy.ops.contour_mocap.import_asf(filepath=str(asf_path)) == {"FINISHED"}
    armature = bpy.context.active_object
    assert bpy.ops.contour_mocap.import_amc(filepath=str(amc_path), start_frame=1) == {"FINISHED"}

    # CMU's motion breaks its own ASF limits on a few bones (lwrist, rthumb) and Blender's Limit
    # Rotation constraints clamp them, as they should; compare the unconstrained pose.
    limited = [c for pose_bone in armature.pose.bones for c in pose_bone.constraints if c.type == "LIMIT_ROTATION"]
    assert pair != "cmu01" or len(limited) > 10, "ASF limits should become Limit Rotation constraints"
    for constraint in limited:
        constraint.mute = True

    asf = read_asf(asf_path)
    motion = _first_frames(read_amc(amc_path, asf), FRAMES)
    rig = asf_rig(asf)
    heads, tails = joint_positions(rig.skeleton, forward_kinematics(rig.skeleton, amc_basis(rig, motion)))
    height = np.ptp(np.vstack([heads.reshape(-1, 3), tails.reshape(-1, 3)]), axis=0).max()
    worst = 0.0
    for f in range(FRAMES):
        bpy.context.scene.frame_set(f + 1)
        blender_heads = np.array([armature.pose.bones[n].head for n in rig.skeleton.names])
        blender_tails = np.array([armature.pose.bones[n].tail for n in rig.skeleton.names])
        worst = max(worst, np.abs(blender_heads - heads[f]).max(), np.abs(blender_tails - tails[f]).max())
    assert worst < 1e-4 * height
