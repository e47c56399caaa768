"""A known motion for the trackers: the Quaternius Husky walking by its own Walk action, plus a
forward travel of 2 % of its length per frame, its silhouette rasterized at 854x480 through a
fixed side-on camera as each frame's subject mask. Shared by bench/tracker_speed.py and
tests/test_paper_tracker.py, so the benchmark and the test measure the same clip."""

import numpy as np

from contour_mocap.core.camera import FrameCamera, Intrinsics
from contour_mocap.core.components import TAIL
from contour_mocap.core.metrics import in_plane_angles, joint_angle_errors
from contour_mocap.core.paper_tracker import _skin
from contour_mocap.core.pose_state import PoseState
from contour_mocap.core.silhouette import project, rasterize
from contour_mocap.core.skeleton import forward_kinematics, joint_positions
from contour_mocap.core.subject_frame import SubjectFrame
from contour_mocap.core.tracker_model import build_tracker_model

SHAPE = (480, 854)
LOCKED = ("Back", "Torso")   # the pelvis end of the spine, locked as the paper locks pelvis and sacrum


def read_husky_walk(data_root):
    """Import the Husky into the current scene and read (skeleton, vertices, triangles, skin,
    armature matrix, Walk basis per frame) from Blender."""
    import bpy
    from contour_mocap.operators import rig_bridge

    bpy.ops.import_scene.gltf(filepath=str(data_root / "quaternius_animated_animals" / "Husky.glb"))
    armature = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    action = rig_bridge.play_action(armature, "Walk")
    skeleton, vertices, triangles, skin = rig_bridge.rig_arrays(armature, rig_bridge.skinned_meshes(armature)[0])
    start, end = (int(v) for v in action.frame_range)
    bases = []
    for frame in range(start, end):          # the last frame repeats the first
        bpy.context.scene.frame_set(frame)
        bases.append(rig_bridge.pose_basis(armature, skeleton))
    return skeleton, vertices, triangles, skin, np.array(armature.matrix_world), bases


def side_on_clip(rig, frames, locked=LOCKED, rest_locked=False):
    """(model, subject frame, camera, true basis per frame, mask per frame) of the walk.

    rest_locked: the locked bones are held at their rest rotation in the true motion too.
    """
    skeleton, vertices, triangles, skin, armature_matrix, bases = rig
    skeleton.locked = np.array([name in locked for name in skeleton.names])
    model = build_tracker_model(skeleton, vertices, skin, triangles, armature_matrix=armature_matrix)
    # the animal walks towards -Y with +Z up; the camera looks at its left side from +X
    subject = SubjectFrame.from_axes(np.zeros(3), np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.0, 1.0]))
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    centre, size = (low + high) / 2, (high - low)[1]
    camera_to_world = np.eye(4)
    camera_to_world[:3, :3] = np.column_stack([[0, 1, 0], [0, 0, 1], [1, 0, 0]])
    camera_to_world[:3, 3] = [centre[0] + 3 * size, centre[1] + 0.1 * size, centre[2]]
    camera = FrameCamera(Intrinsics(SHAPE[1], SHAPE[0], 1350.0, SHAPE[1] / 2, SHAPE[0] / 2), camera_to_world)
    P = camera.projection
    truth, masks = [], []
    for frame in range(frames):
        basis = bases[frame % len(bases)].copy()
        if rest_locked:
            basis[skeleton.locked, :3, :3] = np.eye(3)
        state = PoseState(model, basis)
        state.translate(subject.axes[:, 0] * 0.02 * size * frame)   # ~9 px of travel per frame
        truth.append(state.basis.copy())
        pixels, _ = project(P, _skin(state.skinning_matrices(), skin.joints, model.weights, vertices))
        masks.append(rasterize(pixels[triangles], SHAPE))
    return model, subject, camera, truth, masks


def angle_errors_deg(model, subject, estimates, truth):
    """(F,) mean in-plane joint-angle error per frame, over the bones the tracker moves."""
    skeleton = model.skeleton
    bones = np.flatnonzero((model.components >= 0) & (model.components != TAIL) & ~skeleton.locked)

    def angles(basis):
        world = forward_kinematics(skeleton, basis, root=model.armature_matrix)
        return in_plane_angles(*joint_positions(skeleton, world), subject.matrix)

    errors = []
    for estimate, true in zip(estimates, truth):
        estimated, _ = angles(estimate)
        true_angles, in_plane = angles(true)
        # bones pointing across the plane (shoulders) have no meaningful in-plane angle
        seen = bones[in_plane[bones] > 0.5 * skeleton.lengths[bones]]
        errors.append(np.degrees(joint_angle_errors(estimated, true_angles, model.parents, seen)).mean())
    return np.array(errors)
