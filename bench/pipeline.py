"""The whole pipeline on one benchmark dataset, run as an artist would run it in Blender.

Capture scene through the operators (bench/capture_scene.py), Segment Subject from the first
mask, Fit Initial Pose on the initial frame with the annotated joints as pins (the artist's
initial fit, simulated), Track Forward to the end; then the keyed armature is read back frame by
frame and projected, so what is scored is what the artist would get. The return shape is
docs/benchmarks.md's "What bench.pipeline.run receives and returns".
"""

import tempfile
import time
from pathlib import Path

import bpy
import numpy as np

from contour_mocap.commands.blend_session import run_operator
from contour_mocap.core.fit import joints_of, silhouette_of
from contour_mocap.core.metrics import in_plane_angles
from contour_mocap.core.skeleton import forward_kinematics
from contour_mocap.core.track_run import SOLVERS as TRACKERS
from contour_mocap.operators import tracking as tracking_operator

from . import capture_scene, setting_overrides
from .datasets.contract import Dataset

SOLVERS = list(TRACKERS)


def pin_tracks(clip, frame, targets, pixels, visible):
    """Markers on `frame` at the annotated joints, on clip tracks named after bones (made where
    the clip has none yet): Fit Initial Pose and the trackers read them as pins."""
    width, height = clip.size
    for k, (name, (bone, end)) in enumerate(targets.items()):
        if not visible[k]:
            continue
        x, y = pixels[k]
        track_name = bone if end == "head" else f"{bone} tail"
        track = clip.tracking.tracks.get(track_name) or clip.tracking.tracks.new(name=track_name, frame=frame)
        track.markers.insert_frame(frame, co=(x / width, 1.0 - y / height))


def pin_annotated(clip, dataset, frames, targets):
    """pin_tracks on the scene frame of each dataset frame in `frames` (index + 1), at that
    frame's annotated joints of `targets` (the artist's pins, simulated from the ground truth)."""
    pixels, visible = dataset.joints_2d()
    order = [dataset.joint_names.index(name) for name in targets]
    for f in frames:
        pin_tracks(clip, f + 1, targets, pixels[f][order], visible[f][order])


def track_forward(scene, initial, count, solver, motion):
    """Track Forward from the fit frame to the end of the range, as the artist presses it;
    returns its wall-clock seconds."""
    started = time.perf_counter()
    scene.frame_set(initial + 1)
    if count > initial + 1:
        run_operator(bpy.ops.contour_mocap.track_forward, frame_count=count - initial - 1, solver=solver, **motion)
    return time.perf_counter() - started


def run(dataset_dir, reference, options):
    """Run segmentation, fit and tracking on the dataset; returns predictions per frame. The
    scene stays loaded, so a caller can go on from it (bench.corrections)."""
    dataset = Dataset.open(dataset_dir)
    solver = options.get("solver") or SOLVERS[0]
    work = Path(options.get("work_dir") or tempfile.mkdtemp(prefix="contour_mocap_bench_"))
    work.mkdir(parents=True, exist_ok=True)
    segment_from = 0 if dataset.meta["name"].startswith("davis") else dataset.initial_frame
    armature, segmentation_seconds = capture_scene.build(
        dataset_dir, work / "scene.blend", camera=options.get("camera", "known"), reference=reference,
        segment_from=segment_from, segment_settings={"work_scale": options.get("seg_scale"),
                                                     "seed": options.get("seg_seed"),
                                                     "refine_band": options.get("seg_band"),
                                                     "refine_cut": options.get("seg_edge_cut")},
        true_masks=bool(options.get("true_masks")))
    context = bpy.context
    scene = context.scene
    clip = scene.active_clip
    initial = dataset.initial_frame
    count = len(dataset) if not options.get("frames") else min(len(dataset), initial + 1 + int(options["frames"]))

    names = list(options.get("joint_targets", {}))
    targets = {name: tuple(options["joint_targets"][name]) for name in names}
    scene.frame_set(initial + 1)
    pin_annotated(clip, dataset, [initial], targets)
    context.view_layer.objects.active = armature
    started = time.perf_counter()
    run_operator(bpy.ops.contour_mocap.fit_initial_pose)
    fit_seconds = time.perf_counter() - started
    with setting_overrides.installed(tracking_operator, "SilhouetteTrackerSettings", options.get("tracker_settings")):
        tracking_seconds = track_forward(scene, initial, count, solver, options.get("motion", {}))
    last_run = dict(scene.get("contour_mocap_last_run", {}))
    bpy.ops.wm.save_mainfile()
    return {
        **read_back(context, count, initial, targets),
        "segmentation_keys": [segment_from],
        "blend": str(work / "scene.blend"),
        "timings": {"segmentation_seconds": segmentation_seconds, "tracking_seconds": tracking_seconds,
                    "fit_seconds": fit_seconds,
                    # Track Forward's own time and the part spent inside the tracker
                    "track_operator_seconds": float(last_run.get("seconds", float("nan"))),
                    "tracker_core_seconds": float(last_run.get("tracker_seconds", float("nan")))},
        "solver": solver,
    }


def read_back(context, count, initial, targets):
    """The keyed armature on frames 0..count-1 (scene frames 1..count) read back and projected:
    model silhouettes, the targets' joints in pixels, in-plane angles and the skeleton's bones."""
    from contour_mocap.operators import capture as capture_module
    from contour_mocap.operators import rig_bridge

    scene = context.scene
    capture = capture_module.gather(context)
    model = capture.model
    skeleton = model.skeleton
    subject = capture.subject_frame
    frames = list(range(count))
    segmentation = [capture.mask(f + 1) for f in frames]
    model_masks, angles = [], {n: np.full(count, np.nan) for n in skeleton.names}
    joints = {name: np.full((count, 2), np.nan) for name in targets}
    in_component = model.components >= 0
    skeleton_2d = np.full((count, int(in_component.sum()), 2, 2), np.nan)
    bone_index = {name: skeleton.index(bone) for name, (bone, _) in targets.items()}
    for f in frames:
        if f < initial:
            model_masks.append(None)
            continue
        scene.frame_set(f + 1)
        world = forward_kinematics(skeleton, rig_bridge.pose_basis(capture.armature, skeleton), root=model.armature_matrix)
        P = capture.projection(f + 1)
        model_masks.append(silhouette_of(model, world, P, segmentation[f].shape))
        heads, tails = joints_of(model, world, P)
        skeleton_2d[f] = np.stack([heads[in_component], tails[in_component]], axis=1)
        for name, (bone, end) in targets.items():
            joints[name][f] = (heads if end == "head" else tails)[bone_index[name]]
        world_heads = world[:, :3, 3]
        world_tails = world_heads + world[:, :3, 1] * skeleton.lengths[:, None]
        bone_angles, _ = in_plane_angles(world_heads, world_tails, subject)
        for j, name in enumerate(skeleton.names):
            angles[name][f] = bone_angles[j]
    return {
        "frames": frames,
        "segmentation_masks": segmentation,
        "model_masks": model_masks,
        "joints_2d": joints,
        "angles": angles,
        "skeleton_2d": skeleton_2d,
    }
