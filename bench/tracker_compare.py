"""Both trackers side by side on the benchmark's datasets, from the true first-frame pose.

    .venv/bin/python -m bench.tracker_compare [--dataset NAME ...] [--frames N] [--start F ...] [--out FILE.json]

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
import os
import sys
import time
from pathlib import Path

import numpy as np

from contour_mocap.core import paper_tracker, silhouette_tracker
from contour_mocap.core.camera import FrameCamera
from contour_mocap.core.fit import silhouette_of
from contour_mocap.core.metrics import angle_errors_deg, in_plane_angles, pck, pck_scale, silhouette_iou
from contour_mocap.core.skeleton import forward_kinematics, joint_positions
from contour_mocap.core.track_run import SOLVERS, TrackRun
from contour_mocap.core.tracker_model import build_tracker_model

from . import setting_overrides

REPO = Path(__file__).resolve().parents[1]
DATASETS = REPO / "bench_out" / "datasets"
SETTINGS = {"paper": paper_tracker.TrackerSettings, "silhouette": silhouette_tracker.SilhouetteTrackerSettings}


def tracker_settings(name, overrides):
    """The tracker's settings with the `--setting` overrides (NAME=VALUE strings) that are its
    fields."""
    cls = SETTINGS[name]
    return cls(**setting_overrides.parsed(cls, overrides))


def rig_clip(glb, action_name, frames=None, start=0):
    """(TrackerModel, (F, J, 4, 4) bases) of a glTF rig playing `action_name` from `start`, the
    bases being the FK-equivalent of Blender's evaluated pose (IK and constraints baked in)."""
    import bpy
    from contour_mocap.bench.datasets.gltf import import_rig
    from contour_mocap.operators import rig_bridge

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    armature, meshes = import_rig(glb)
    action = rig_bridge.play_action(armature, action_name)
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


# the Quaternius animals face world -y; x = travel, y = up, z = towards a side camera
QUATERNIUS_SUBJECT = np.array([[0.0, 0.0, -1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0],
                               [0.0, 0.0, 0.0, 1.0]])


def side_clip(glb, action_name, frames, width, height, subject_frame=QUATERNIUS_SUBJECT):
    """(model, bases, projections, masks) of a rig playing its action filmed side-on at
    width x height (the focal scaled from 830 px at 854 wide), silhouettes by the core rasterizer."""
    model, bases = rig_clip(glb, action_name, frames=frames)
    projections = side_camera(model, bases, subject_frame, width=width, height=height, focal=830.0 * width / 854)
    return model, bases, projections, model_masks(model, bases, projections, (height, width))


def model_masks(model, bases, projections, shape):
    """The model's silhouettes drawn by the core rasterizer: the synthetic subject masks."""
    world = forward_kinematics(model.skeleton, bases, root=model.armature_matrix)
    return [silhouette_of(model, w, P, shape) for w, P in zip(world, projections)]


def score(model, dataset, bases, frames):
    """Silhouette IoU, PCK@0.1/0.2 and angle error (degrees) of tracked `bases` on `frames`."""
    cameras = dataset.cameras()
    names = model.skeleton.names
    joint_bones = dataset.meta["joints"].get("bones")
    truth_2d, visible = dataset.joints_2d()
    frame_matrix = dataset.subject_frame().matrix
    ious, predicted, scales = [], [], []
    angle_names, angle_truth = dataset.meta["angles"]["names"], dataset.angles()[1]
    angle_bones = [names.index(n) for n in angle_names]
    angles = []
    for basis, f in zip(bases, frames):
        world = forward_kinematics(model.skeleton, basis, root=model.armature_matrix)
        P = cameras[f].projection
        truth = dataset.read_mask(f)
        ious.append(silhouette_iou(silhouette_of(model, world, P, truth.shape), truth))
        heads, tails = joint_positions(model.skeleton, world)
        points = np.array([(heads if end == "head" else tails)[names.index(bone)] for bone, end in joint_bones])
        predicted.append(cameras[f].project(points))
        scales.append(pck_scale(truth))
        angles.append(in_plane_angles(heads, tails, frame_matrix)[0][angle_bones])
    predicted = np.array(predicted)
    truth_2d, visible = truth_2d[frames], visible[frames]
    return {"silhouette_iou_mean": float(np.mean(ious)), "silhouette_iou_min": float(np.min(ious)),
            "pck_0.1": pck(predicted, truth_2d, visible, scales, 0.1),
            "pck_0.2": pck(predicted, truth_2d, visible, scales, 0.2),
            "angle_error_deg": float(np.nanmean(angle_errors_deg(np.array(angles), angle_truth[frames])))}


def compare(dataset_dir, frames=None, trackers=("paper", "silhouette"), overrides=None, starts=None):
    """Scores of each tracker on a gltf dataset from its true pose on the initial frame, or on
    each of `starts` (runs of `frames` frames from each, scores averaged: these fits are chaotic,
    so one run is a sample)."""
    from contour_mocap.bench.datasets.contract import Dataset

    dataset = Dataset.open(dataset_dir)
    reference = dataset.meta["reference"]
    if reference.get("kind") != "gltf":
        raise SystemExit(f"{dataset.name}: no true first-frame pose (only gltf sets have one)")
    if not starts:
        return _compare_from(dataset, dataset.initial_frame, frames, trackers, overrides)
    runs = [_compare_from(dataset, start, frames, trackers, overrides) for start in starts]
    rows = {}
    for name in trackers:
        each = [run[name] for run in runs]
        rows[name] = {key: float(np.mean([row[key] for row in each])) for key in each[0]}
        rows[name]["pck_0.1_per_start"] = [row["pck_0.1"] for row in each]
        print(dataset.name, name, "mean of starts", list(starts),
              json.dumps({k: np.round(v, 3).tolist() for k, v in rows[name].items()}), flush=True)
    return rows


def _cpu_seconds():
    """CPU time of this process and of its ended children: the tracker's second process
    (core.second_process) ends with its run, so a run's CPU time counts both."""
    times = os.times()
    return times.user + times.system + times.children_user + times.children_system


def _compare_from(dataset, start, frames, trackers, overrides):
    reference = dataset.meta["reference"]
    count = min(len(dataset), start + frames if frames else len(dataset))
    model, bases = rig_clip(reference["path"], reference["action"], frames=count)
    cameras = dataset.cameras()
    subject = dataset.subject_frame().matrix
    order = list(range(start, count))
    masks = [dataset.read_mask(f) for f in order]
    mask_of = dict(zip(order, masks)).__getitem__
    rows = {}
    for name in trackers:
        settings = tracker_settings(name, overrides or ())
        began, began_cpu = time.perf_counter(), _cpu_seconds()
        # as the operators drive it: frame by frame, then the run's leg relabelling
        run = TrackRun(model, start, bases[start], order[1:], mask_of, lambda f: cameras[f].projection, subject,
                       solver=name, settings=settings)
        run.run()
        run.relabel()
        tracked = [t.basis for t in run.done]
        flagged = sum(t.doubtful for t in run.done)
        seconds, cpu = time.perf_counter() - began, _cpu_seconds() - began_cpu
        rows[name] = {**score(model, dataset, tracked, order[1:]), "fps": len(tracked) / seconds,
                      "cpu_fps": len(tracked) / cpu,
                      "frames": len(tracked), "flagged": flagged}
        print(dataset.name, name, "from", start, json.dumps({k: round(v, 3) for k, v in rows[name].items()}), flush=True)
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", action="append",
                        help="dataset folder name under bench_out/datasets (default: the gltf Walk sets)")
    parser.add_argument("--frames", type=int, default=None, help="track at most this many frames")
    parser.add_argument("--start", type=int, action="append", dest="starts",
                        help="start from the true pose of this frame (repeat: scores averaged over the runs)")
    parser.add_argument("--tracker", action="append", choices=sorted(SOLVERS))
    parser.add_argument("--out", type=Path, default=None, help="write the scores as JSON")
    parser.add_argument("--setting", action="append", default=[], metavar="NAME=VALUE",
                        help="override a tracker setting (applied to each tracker that has it)")
    args = parser.parse_args(argv)
    overrides = args.setting
    unknown = setting_overrides.unknown(SETTINGS.values(), overrides)
    if unknown:
        parser.error(f"no tracker has the setting(s) {', '.join(unknown)}")
    names = args.dataset or ["gltf_Husky.glb_Walk", "gltf_Fox.glb_Walk"]
    results = {name: compare(DATASETS / name, args.frames, tuple(args.tracker or ("paper", "silhouette")), overrides,
                             args.starts)
               for name in names}
    if args.out:
        args.out.write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
