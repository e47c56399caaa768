"""Both trackers side by side on the benchmark's datasets, from the true first-frame pose.

    .venv/bin/python -m bench.tracker_compare [--dataset NAME ...] [--frames N] [--out FILE.json]

Until `bench.pipeline` runs the trackers from its own fit and segmentation, this isolates the
tracker: it starts from the rig's true pose on the initial frame, tracks through the dataset's
ground-truth masks with the dataset's cameras, and scores silhouette IoU, PCK@0.1/0.2 (rig
joints, unit sqrt(mask area)), in-plane angle error and tracking speed for each tracker. Only
datasets filmed from a rig the script can pose (the gltf sets) have a true first-frame pose.

It also makes the synthetic clips the tests use (`rig_clip`, `side_camera`, `model_masks`): a rig's
action evaluated by Blender, its silhouettes drawn by the core rasterizer.
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from contour_mocap.core import paper_tracker, silhouette_tracker
from contour_mocap.core.camera import FrameCamera
from contour_mocap.core.fit import silhouette_of
from contour_mocap.core.metrics import angle_errors_deg, in_plane_angles, pck, pck_scale, silhouette_iou
from contour_mocap.core.skeleton import forward_kinematics, joint_positions
from contour_mocap.core.tracker_model import build_tracker_model

REPO = Path(__file__).resolve().parents[1]
DATASETS = REPO / "bench_out" / "datasets"
TRACKERS = {"paper": paper_tracker, "silhouette": silhouette_tracker}


def rig_clip(glb, action_name, frames=None, start=0):
    """(TrackerModel, (F, J, 4, 4) bases) of a glTF rig playing `action_name` from `start`, the
    bases being the FK-equivalent of Blender's evaluated pose (IK and constraints baked in)."""
    import bpy
    from contour_mocap.bench.datasets.gltf import import_rig
    from contour_mocap.operators import rig_bridge

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    armature, meshes = import_rig(glb)
    action = bpy.data.actions[action_name]
    armature.animation_data_create()
    armature.animation_data.action = action
    if action.slots:
        armature.animation_data.action_slot = action.slots[0]
    first, last = (int(round(v)) for v in action.frame_range)
    period = max(last - first, 1)
    count = int(frames) if frames else period
    skeleton, vertices, triangles, skin = rig_bridge.rig_arrays(armature, meshes[0])
    model = build_tracker_model(skeleton, vertices, skin, triangles,
                                armature_matrix=np.array(armature.matrix_world))
    relative = skeleton.relative_rest()
    bases = []
    for i in range(count):
        scene.frame_set(first + (start + i) % period)
        posed = np.stack([np.array(armature.pose.bones[name].matrix) for name in skeleton.names])
        parent = np.where(skeleton.parents[:, None, None] >= 0, posed[np.maximum(skeleton.parents, 0)], np.eye(4))
        bases.append(np.linalg.inv(relative) @ np.linalg.inv(parent) @ posed)
    return model, np.array(bases)


def side_camera(model, bases, subject_frame, width=854, height=480, focal=830.0, span=0.5, elevation_deg=8.0):
    """(F, 3, 4) projections of a camera on the subject frame's +z side, following the joints'
    centre, far enough that the rest mesh spans `span` of the image width."""
    from contour_mocap.core.camera import Intrinsics

    axes = np.asarray(subject_frame)[:3, :3]
    world = forward_kinematics(model.skeleton, bases, root=model.armature_matrix)
    centres = world[:, :, :3, 3].mean(axis=1)
    intrinsics = Intrinsics(width, height, focal, width / 2, height / 2)
    e = np.radians(elevation_deg)
    size = np.ptp(model.rest_vertices, axis=0).max()
    distance = focal * size / (span * width)
    out = []
    for centre in centres:
        back = axes[:, 2] * np.cos(e) + axes[:, 1] * np.sin(e)      # camera +Z (looks down -Z)
        up = axes[:, 1] - (axes[:, 1] @ back) * back
        up /= np.linalg.norm(up)
        camera = np.eye(4)
        camera[:3, 0], camera[:3, 1], camera[:3, 2] = np.cross(up, back), up, back
        camera[:3, 3] = centre + distance * back
        out.append(FrameCamera(intrinsics, camera).projection)
    return np.array(out)


def model_masks(model, bases, projections, shape):
    """The model's silhouettes drawn by the core rasterizer: the synthetic subject masks."""
    world = forward_kinematics(model.skeleton, bases, root=model.armature_matrix)
    return [silhouette_of(model, w, P, shape) for w, P in zip(world, projections)]
