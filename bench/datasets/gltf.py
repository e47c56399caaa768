"""`gltf:<file.glb>:<action>`: a glTF rig playing one of its own actions, filmed by the moving
camera of synthetic_scene over a textured ground. The action loops when more frames are asked
for than it has. The rig's forward direction (for the subject frame's x) is taken from its rest
pose: from the mean of its bone heads towards the head-most bone (a bone named like "head")."""

from pathlib import Path

import bpy
import numpy as np

from contour_mocap.core.errors import InputError
from contour_mocap.operators import rig_bridge

from . import synthetic_scene
from .joint_targets import badja_correspondences, rig_key
from .contract import write_meta

FPS = 24


def import_rig(path):
    """Import the file into the current (empty) scene: (armature, skinned meshes)."""
    bpy.ops.import_scene.gltf(filepath=str(path))
    scene = bpy.context.scene
    armatures = [o for o in scene.objects if o.type == "ARMATURE"]
    if len(armatures) != 1:
        raise InputError(f"{path}: expected one armature, found {len(armatures)}")
    armature = armatures[0]
    meshes = [o for o in scene.objects if o.type == "MESH"
              and any(m.type == "ARMATURE" and m.object == armature for m in o.modifiers)]
    for obj in scene.objects:
        if obj.type == "MESH" and obj not in meshes:
            obj.hide_render = True  # the importer's bone-shape icosphere and the like
    return armature, meshes


def forward_direction(armature):
    """World direction the rig faces at rest, flattened onto the ground."""
    world = np.array(armature.matrix_world)
    heads = {b.name: world[:3, :3] @ np.array(b.head_local) + world[:3, 3] for b in armature.data.bones}
    head_names = [n for n in heads if "head" in n.lower()]
    if not head_names:
        raise InputError("the rig has no bone named like 'head' to tell which way it faces")
    forward = heads[head_names[0]] - np.mean(list(heads.values()), axis=0)
    forward[2] = 0.0
    return forward / np.linalg.norm(forward)


def badja_points(glb):
    """[(BADJA name, bone, end)] of the rig, if bench/correspondences has a file for it."""
    try:
        table = badja_correspondences(rig_key(glb))
    except InputError:
        return []
    return [(name, bone, end) for name, (bone, end) in table.items()]


def build(glb, action_name, out_dir, frames=None, width=854, height=480):
    """Render the dataset into out_dir; frames defaults to two loops of the action."""
    glb = Path(glb)
    if not glb.is_file():
        raise InputError(f"no such glTF file: {glb}")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    armature, meshes = import_rig(glb)
    if action_name not in bpy.data.actions:
        raise InputError(f"{glb.name} has no action {action_name!r}; it has {sorted(a.name for a in bpy.data.actions)}")
    action = rig_bridge.play_action(armature, action_name)
    start, end = (int(round(v)) for v in action.frame_range)
    period = max(end - start, 1)
    count = int(frames) if frames else 2 * period
    scene.render.fps = FPS

    def set_pose(i):
        scene.frame_set(start + i % period)

    forward = forward_direction(armature)
    reference = {"kind": "gltf", "path": str(glb.resolve()), "action": action_name}
    meta = synthetic_scene.film(scene, armature, meshes, set_pose, count, out_dir, forward_hint=forward,
                                leaf_tails=False, name=f"gltf:{glb.name}:{action_name}", reference=reference,
                                fps=FPS, width=width, height=height, badja_joints=badja_points(glb),
                                seed=len(glb.name))
    write_meta(out_dir, meta)
    return Path(out_dir)
