"""`demo`: the default dog walking, then sitting (the paper's two results), filmed by the moving
camera of synthetic_scene over a textured ground. The motion is bench/datasets/dog_motion.py,
posed directly on the armature frame by frame (no keys: the ground truth is read back from the
posed armature, so what is rendered is what is scored)."""

from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix, Quaternion

from contour_mocap.core.errors import InputError

from . import dog_motion, synthetic_scene
from .joint_targets import badja_correspondences
from .contract import write_meta

ASSETS = Path(__file__).resolve().parent.parent.parent / "assets" / "default_dog"
FPS = 24
DEFAULT_FRAMES = 84
PIVOT_BONE = "lowerback"   # its head is the ASF root: the body pitches about it


def add_default_dog(context):
    """The default dog's armature and skinned mesh, through Add Default Dog: (armature, mesh)."""
    if bpy.ops.contour_mocap.add_default_dog() != {"FINISHED"}:
        raise InputError("Add Default Dog did not finish")
    armature = context.view_layer.objects.active
    return armature, armature.contour_mocap_rig.mesh


def in_plane_axes(armature, names):
    """Each bone's local axis that is the armature's +z (the motion-plane normal) at rest."""
    axes = {}
    for name in names:
        rest = np.array(armature.data.bones[name].matrix_local)[:3, :3]
        axes[name] = rest.T @ np.array([0.0, 0.0, 1.0])
    return axes


def poser(context, armature, motion):
    """set_pose(i): the armature at clip frame i of `motion`."""
    names = [n for n in motion.angles if n in armature.pose.bones]
    axes = in_plane_axes(armature, names)
    for name in names:
        armature.pose.bones[name].rotation_mode = "QUATERNION"
    base = armature.matrix_world.copy()
    pivot = np.array(armature.data.bones[PIVOT_BONE].head_local)

    def set_pose(i):
        for name in names:
            armature.pose.bones[name].rotation_quaternion = Quaternion(axes[name], float(motion.angles[name][i]))
        lift = Matrix.Translation((float(pivot[0] + motion.root_x[i]), float(pivot[1] + motion.root_dy[i]), float(pivot[2])))
        pitch = Matrix.Rotation(float(motion.root_pitch[i]), 4, "Z")
        armature.matrix_world = base @ lift @ pitch @ Matrix.Translation(tuple(-pivot))
        context.view_layer.update()

    return set_pose


def build(out_dir, frames=None, width=854, height=480):
    """Render the demo dataset into out_dir."""
    count = int(frames or DEFAULT_FRAMES)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if not hasattr(bpy.types, "CONTOUR_MOCAP_OT_import_asf"):
        import contour_mocap
        contour_mocap.register()
    context = bpy.context
    scene = context.scene
    scene.render.fps = FPS
    armature, mesh = add_default_dog(context)
    motion = dog_motion.walk_then_sit(count)
    set_pose = poser(context, armature, motion)
    forward = np.array(armature.matrix_world)[:3, 0]   # the dog's nose points along its +x
    walk, sit, hold = dog_motion.phases(count)
    reference = {"kind": "default_dog", "path": str(ASSETS), "action": None,
                 "motion": {"walk_frames": walk, "sit_frames": sit, "hold_frames": hold}}
    meta = synthetic_scene.film(scene, armature, [mesh], set_pose, count, out_dir, forward_hint=forward,
                                leaf_tails=True, name="demo", reference=reference, fps=FPS,
                                width=width, height=height, seed=7,
                                badja_joints=[(n, b, e) for n, (b, e) in badja_correspondences("default_dog").items()])
    write_meta(out_dir, meta)
    return Path(out_dir)
