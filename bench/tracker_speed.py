"""Speed and accuracy of the paper's tracker (core/paper_tracker.py) on one thread.

The Quaternius Husky (3,937 vertices, 49 bones) walks by its own Walk action plus a forward
travel of 2 % of its length per frame; each frame's subject mask is its silhouette rasterized at
854x480 through a fixed side-on camera. The tracker starts from the true first pose. Prints the
frame rate, where the time goes (counts per frame, cost of one outline refresh and of one bone's
error evaluation, cProfile's top functions) and the accuracy (silhouette IoU, in-plane
joint-angle error), next to simply holding the first pose.

    .venv/bin/python -m bench.tracker_speed [--frames 36] [--profile] [--setting name=value ...]
"""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import ast
import cProfile
import pstats
import sys
import time
from pathlib import Path

import cv2
import numpy as np

DATA = Path(__file__).resolve().parent.parent.parent / "shared" / "data"
SHAPE = (480, 854)
LOCKED = ("Back", "Torso")


def husky_walk(frames):
    import bpy
    from contour_mocap.operators import rig_bridge

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(DATA / "quaternius_animated_animals" / "Husky.glb"))
    armature = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    action = bpy.data.actions["Walk"]
    armature.animation_data.action = action
    armature.animation_data.action_slot = action.slots[0]
    skeleton, vertices, triangles, skin = rig_bridge.rig_arrays(armature, rig_bridge.skinned_meshes(armature)[0])
    start, end = (int(v) for v in action.frame_range)
    bases = []
    for frame in range(start, end):
        bpy.context.scene.frame_set(frame)
        bases.append(rig_bridge.pose_basis(armature, skeleton))
    return skeleton, vertices, triangles, skin, np.array(armature.matrix_world), [bases[f % len(bases)] for f in range(frames)]


def scene(frames):
    from contour_mocap.core.camera import FrameCamera, Intrinsics
    from contour_mocap.core.paper_tracker import _skin
    from contour_mocap.core.pose_state import PoseState
    from contour_mocap.core.silhouette import project, rasterize
    from contour_mocap.core.subject_frame import SubjectFrame
    from contour_mocap.core.tracker_model import build_tracker_model

    skeleton, vertices, triangles, skin, armature_matrix, bases = husky_walk(frames)
    skeleton.locked = np.array([name in LOCKED for name in skeleton.names])
    model = build_tracker_model(skeleton, vertices, skin, triangles, armature_matrix=armature_matrix)
    subject = SubjectFrame.from_axes(np.zeros(3), np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.0, 1.0]))
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    centre, size = (low + high) / 2, (high - low)[1]
    camera_to_world = np.eye(4)
    camera_to_world[:3, :3] = np.column_stack([[0, 1, 0], [0, 0, 1], [1, 0, 0]])
    camera_to_world[:3, 3] = [centre[0] + 3 * size, centre[1] + 0.1 * size, centre[2]]
    P = FrameCamera(Intrinsics(SHAPE[1], SHAPE[0], 1350.0, SHAPE[1] / 2, SHAPE[0] / 2), camera_to_world).projection
    truth, masks = [], []
    for frame, basis in enumerate(bases):
        state = PoseState(model, basis)
        state.translate(subject.axes[:, 0] * 0.02 * size * frame)
        truth.append(state.basis.copy())
        pixels, _ = project(P, _skin(state.skinning_matrices(), skin.joints, model.weights, vertices))
        masks.append(rasterize(pixels[triangles], SHAPE))
    return model, subject, P, truth, masks


def accuracy(model, subject, truth, bases):
    from contour_mocap.core.components import TAIL
    from contour_mocap.core.metrics import in_plane_angles, joint_angle_errors
    from contour_mocap.core.skeleton import forward_kinematics, joint_positions

    skeleton = model.skeleton
    bones = np.flatnonzero((model.components >= 0) & (model.components != TAIL) & ~skeleton.locked)
    errors = []
    for estimate, true in zip(bases, truth):
        angles, _ = in_plane_angles(*joint_positions(skeleton, forward_kinematics(skeleton, estimate, root=model.armature_matrix)),
                                    subject.matrix)
        true_angles, in_plane = in_plane_angles(
            *joint_positions(skeleton, forward_kinematics(skeleton, true, root=model.armature_matrix)), subject.matrix)
        seen = bones[in_plane[bones] > 0.5 * skeleton.lengths[bones]]
        errors.append(np.degrees(joint_angle_errors(angles, true_angles, model.parents, seen)).mean())
    return float(np.mean(errors))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=36)
    parser.add_argument("--profile", action="store_true", help="print cProfile's top functions")
    parser.add_argument("--setting", action="append", default=[], help="a TrackerSettings field, name=value")
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    from contour_mocap.core.metrics import silhouette_iou
    from contour_mocap.core.paper_tracker import TrackerSettings, _FrameFit, start_tracking, track_sequence

    overrides = {}
    for item in args.setting:
        name, value = item.split("=", 1)
        overrides[name] = ast.literal_eval(value) if value[:1] not in "'\"" and not value.isalpha() else value.strip("'\"")
    settings = TrackerSettings(**overrides)
    model, subject, P, truth, masks = scene(args.frames)
    print(f"model: {len(model.rest_vertices)} vertices, {len(model.triangles)} triangles, {len(model.skeleton)} bones; "
          f"{args.frames} frames at {SHAPE[1]}x{SHAPE[0]}; settings {settings}")

    # the cost of the two building blocks
    state = start_tracking(model, truth[0], masks[0], P, subject.matrix, settings)
    fit = _FrameFit(model, truth[0], state.errors, masks[1], P, subject.matrix, settings)
    repeats = 20
    started = time.perf_counter()
    for _ in range(repeats):
        fit.refresh()
    refresh_ms = (time.perf_counter() - started) / repeats * 1e3
    leg = model.skeleton.names.index("FrontUpperLeg.L")
    started = time.perf_counter()
    for _ in range(200):
        fit.evaluate(fit.points_of(leg))
    evaluate_ms = (time.perf_counter() - started) / 200 * 1e3
    print(f"one outline refresh {refresh_ms:.2f} ms ({len(fit.point_bone)} contour points); "
          f"one bone's E_p/E_n ({fit.starts[leg + 1] - fit.starts[leg]} points) {evaluate_ms:.3f} ms")

    profiler = cProfile.Profile() if args.profile else None
    if profiler:
        profiler.enable()
    started, cpu = time.perf_counter(), time.process_time()
    results = track_sequence(model, truth[0], masks, [P] * args.frames, subject.matrix, settings)
    wall, cpu = time.perf_counter() - started, time.process_time() - cpu
    if profiler:
        profiler.disable()
    tracked = args.frames - 1
    counts = {key: np.mean([r.counts[key] for r in results[1:]]) for key in results[1].counts}
    print(f"tracking: {tracked / wall:.2f} frames/s wall, {tracked / cpu:.2f} frames/s CPU "
          f"({wall / tracked * 1e3:.0f} ms per frame); per frame: "
          + ", ".join(f"{key} {value:.0f}" for key, value in counts.items()))
    iou = np.array([r.fit_score for r in results[1:]])
    held_iou = np.array([silhouette_iou(masks[0], m) for m in masks[1:]])
    print(f"silhouette IoU: mean {iou.mean():.3f}, min {iou.min():.3f} (holding the first pose: {held_iou.mean():.3f})")
    print(f"in-plane joint-angle error: {accuracy(model, subject, truth[1:], [r.basis for r in results[1:]]):.2f} deg "
          f"(holding the first pose: {accuracy(model, subject, truth[1:], [truth[0]] * tracked):.2f} deg)")
    if profiler:
        pstats.Stats(profiler).sort_stats("tottime").print_stats(14)
    return 0


if __name__ == "__main__":
    sys.exit(main())
