"""The artist's workflow through the real operators on footage rendered by the test: a capture
scene (clip, camera, Subject Plane, default dog, segmentation), Fit Initial Pose, Track Forward,
a correction keyed by hand and Propagate Correction; the headless command gives the same keys."""

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from conftest import DATA, REPO, ensure_registered

FRAMES = 34
SIZE = (320, 180)


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    """A saved capture scene of the demo footage, built once per module through the operators."""
    from contour_mocap.bench import capture_scene, datasets

    ensure_registered()
    root = tmp_path_factory.mktemp("workflow")
    dataset = datasets.build("demo", root / "datasets", DATA, FRAMES, SIZE)
    blend = root / "scene.blend"
    capture_scene.build(dataset.root, blend, camera="known")
    return dataset, blend


def _open(bpy, blend, tmp_path):
    """A private copy of the scene (and its mask cache) for one test, beside the original so the
    footage's relative path still holds."""
    target = blend.with_name(f"{tmp_path.parent.name}_{tmp_path.name}.blend")
    shutil.copyfile(blend, target)
    masks = blend.with_name(f"{blend.stem}_masks")
    shutil.copytree(masks, target.with_name(f"{target.stem}_masks"))
    bpy.ops.wm.open_mainfile(filepath=str(target))
    return target


def _fitted(bpy, blend, tmp_path, track_frames=0, solver=None):
    """A private copy of the scene with the model fitted on frame 1 (poses only) and, when asked,
    tracked over the next frames; returns (scene, armature)."""
    _open(bpy, blend, tmp_path)
    scene = bpy.context.scene
    scene.frame_set(1)
    assert bpy.ops.contour_mocap.fit_initial_pose(fit_bone_scales=False) == {"FINISHED"}
    if track_frames:
        options = {"solver": solver} if solver else {}
        assert bpy.ops.contour_mocap.track_forward(frame_count=track_frames, **options) == {"FINISHED"}
    return scene, next(o for o in scene.objects if o.type == "ARMATURE")


def _pose_keys(armature):
    from bpy_extras import anim_utils

    animation = armature.animation_data
    channelbag = anim_utils.action_get_channelbag_for_slot(animation.action, animation.action_slot)
    keys = {}
    for curve in channelbag.fcurves:
        if curve.data_path.startswith("pose.bones"):
            points = np.empty(len(curve.keyframe_points) * 2)
            curve.keyframe_points.foreach_get("co", points)
            keys[(curve.data_path, curve.array_index)] = points.reshape(-1, 2)
    return keys


def _keyed_frames(keys):
    return sorted({int(f) for points in keys.values() for f in points[:, 0]})


def _model_iou(bpy, dataset, frames):
    from contour_mocap.core.fit import silhouette_of
    from contour_mocap.core.metrics import silhouette_iou
    from contour_mocap.core.skeleton import forward_kinematics
    from contour_mocap.operators import capture, rig_bridge

    scene_capture = capture.gather(bpy.context)
    model = scene_capture.model
    scores = []
    for frame in frames:
        bpy.context.scene.frame_set(frame)
        world = forward_kinematics(model.skeleton, rig_bridge.pose_basis(scene_capture.armature, model.skeleton),
                                   root=model.armature_matrix)
        silhouette = silhouette_of(model, world, scene_capture.projection(frame), SIZE[::-1])
        scores.append(silhouette_iou(silhouette, dataset.read_mask(frame - 1)))
    return np.array(scores)


def _pin_joints(bpy, dataset):
    """The artist's joint pins on frame 1: clip tracks named after bones at the true joints."""
    from contour_mocap.bench.datasets.joint_targets import joint_targets
    from contour_mocap.bench.pipeline import pin_annotated

    pin_annotated(bpy.context.scene.active_clip, dataset, [0], joint_targets(dataset, "default_dog"))


def test_fit_then_track_keys_every_frame(blender, scene_file, tmp_path):
    bpy = blender
    dataset, blend = scene_file
    _open(bpy, blend, tmp_path)
    scene = bpy.context.scene
    scene.frame_set(1)
    _pin_joints(bpy, dataset)
    assert bpy.ops.contour_mocap.fit_initial_pose() == {"FINISHED"}
    assert bpy.ops.contour_mocap.track_forward(solver="silhouette") == {"FINISHED"}
    armature = next(o for o in scene.objects if o.type == "ARMATURE")
    keys = _pose_keys(armature)
    assert _keyed_frames(keys) == list(range(1, FRAMES + 1))
    scores = _model_iou(bpy, dataset, range(2, FRAMES + 1))
    print(f"keyed model vs ground-truth masks: mean IoU {scores.mean():.3f}, min {scores.min():.3f}")
    assert scores[:5].mean() > 0.5 and scores.mean() > 0.4 and scores.min() > 0.25


def test_paper_tracker_runs_through_the_operator(blender, scene_file, tmp_path):
    bpy = blender
    _, blend = scene_file
    _, armature = _fitted(bpy, blend, tmp_path, 2, "paper")
    assert _keyed_frames(_pose_keys(armature)) == [1, 2, 3]


def test_correction_survives_track_and_propagate(blender, scene_file, tmp_path):
    bpy = blender
    _, blend = scene_file
    scene, armature = _fitted(bpy, blend, tmp_path, 16, "silhouette")
    tracked = _pose_keys(armature)

    # the artist corrects frame 9: bends a leg and keys it
    scene.frame_set(9)
    bone = armature.pose.bones["lhumerus"]
    bone.rotation_euler[2] += 0.35
    bone.keyframe_insert("rotation_euler", frame=9)
    corrected = {k: v.copy() for k, v in _pose_keys(armature).items()}

    # tracking again from frame 1 stops before the corrected frame
    scene.frame_set(1)
    assert bpy.ops.contour_mocap.track_forward(frame_count=16, solver="silhouette") == {"FINISHED"}
    after_track = _pose_keys(armature)
    for channel, points in corrected.items():
        at_nine = points[points[:, 0] == 9]
        assert np.array_equal(after_track[channel][after_track[channel][:, 0] == 9], at_nine), channel

    # propagating from the correction changes the neighbours toward it, never the correction
    scene.frame_set(9)
    assert bpy.ops.contour_mocap.propagate_correction(frame_count=4, solver="silhouette") == {"FINISHED"}
    after = _pose_keys(armature)
    path = ('pose.bones["lhumerus"].rotation_euler', 2)
    for channel, points in corrected.items():
        assert np.array_equal(after[channel][after[channel][:, 0] == 9], points[points[:, 0] == 9]), channel
    value = lambda keys, frame: float(keys[path][keys[path][:, 0] == frame][0, 1])  # noqa: E731
    target = value(corrected, 9)
    moved = [abs(value(after, f) - target) < abs(value(tracked, f) - target) for f in (8, 10)]
    assert any(moved), "propagation should pull at least one neighbour toward the correction"


_OPERATOR_RUN = """
import sys, bpy, contour_mocap
contour_mocap.register()
bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
bpy.context.scene.frame_set(1)
assert bpy.ops.contour_mocap.track_forward(frame_count=5, solver="silhouette") == {"FINISHED"}
bpy.ops.wm.save_mainfile()
"""


def test_headless_command_gives_the_operators_keys(blender, scene_file, tmp_path):
    """The command and the button (the operator, called as the sidebar calls it) write the same
    keys. Both run in fresh processes, so nothing earlier tests left in this one can differ."""
    import sys

    bpy = blender
    _, blend = scene_file
    headless = _open(bpy, blend, tmp_path / "a")
    command = [str(REPO / "tools" / "contour-mocap"), "track", "--blend", str(headless), "--start", "1", "--end", "6",
               "--solver", "silhouette", "--save"]
    finished = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert finished.returncode == 0, finished.stderr[-2000:]
    summary = json.loads(finished.stdout.strip().splitlines()[-1])
    assert isinstance(summary["flagged"], list) and set(summary["relabelled"]) <= set(range(2, 7))
    by_button = _open(bpy, blend, tmp_path / "b")
    finished = subprocess.run([sys.executable, "-c", _OPERATOR_RUN, str(by_button)], capture_output=True, text=True,
                              timeout=600)
    assert finished.returncode == 0, finished.stderr[-2000:]

    keys = []
    for path in (headless, by_button):
        bpy.ops.wm.open_mainfile(filepath=str(path))
        keys.append(_pose_keys(next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")))
    from_command, from_operator = keys
    assert from_command.keys() == from_operator.keys() and from_command
    assert _keyed_frames(from_command) == [2, 3, 4, 5, 6]
    for channel in from_command:
        assert np.array_equal(from_command[channel], from_operator[channel]), channel


def test_stopping_halfway_keeps_only_finished_frames(blender, scene_file, tmp_path):
    bpy = blender
    from contour_mocap.operators.tracking import CONTOUR_MOCAP_OT_track_forward

    _, blend = scene_file
    _open(bpy, blend, tmp_path)
    scene = bpy.context.scene
    scene.frame_set(1)
    armature = next(o for o in scene.objects if o.type == "ARMATURE")
    assert armature.animation_data is None or armature.animation_data.action is None

    class Report:
        messages = []

        def report(self, level, message):
            self.messages.append((level, message))

    # the modal path: prepare, a few timer ticks' worth of frames, then Esc
    operator = Report()
    operator.frame_count, operator.solver = 10, "silhouette"
    operator.turns, operator.depth, operator.leg_abduction, operator.use_pins = True, True, False, True
    operator.relabel_legs = True
    for name in ("_prepare", "_make_runs", "_run", "_settings", "_pins_of", "_step", "_finish", "_done_count"):
        setattr(operator, name, getattr(CONTOUR_MOCAP_OT_track_forward, name).__get__(operator))
    operator._prepare(bpy.context)
    for _ in range(3):
        operator._step()
    assert operator._finish(bpy.context, stopped=True) == {"FINISHED"}
    assert _keyed_frames(_pose_keys(armature)) == [2, 3, 4]
    assert "stopped" in operator.messages[-1][1]


def test_smoothing_keeps_artist_keys_bit_for_bit(blender, scene_file, tmp_path):
    bpy = blender
    _, blend = scene_file
    scene, armature = _fitted(bpy, blend, tmp_path, 10)
    scene.frame_set(6)
    armature.pose.bones["rfemur"].rotation_euler[2] -= 0.3
    armature.pose.bones["rfemur"].keyframe_insert("rotation_euler", frame=6)
    before = {k: v.copy() for k, v in _pose_keys(armature).items()}
    assert bpy.ops.contour_mocap.smooth_keys(sigma=2.0) == {"FINISHED"}
    after = _pose_keys(armature)
    changed = False
    for channel, points in before.items():
        for frame in (1, 6):   # the fit's keys and the correction are the artist's
            assert np.array_equal(after[channel][after[channel][:, 0] == frame], points[points[:, 0] == frame]), channel
        changed |= not np.array_equal(after[channel], points)
    assert changed, "smoothing should move some tracked key"


def test_tracked_action_exports_to_bvh_and_reads_back(blender, scene_file, tmp_path):
    """Blender's own BVH exporter takes the tracked action unchanged; reimported, the joints move
    the same way (BVH is offsets + rotations, so positions are compared up to the root's place,
    and relative to each rig's size: BVH holds no pose scale, so the fit's overall scale, its
    stand-in for the camera distance, is not carried)."""
    bpy = blender
    _, blend = scene_file
    scene, armature = _fitted(bpy, blend, tmp_path, 6)
    for obj in bpy.context.selected_objects:
        obj.select_set(False)
    armature.select_set(True)
    bpy.context.view_layer.objects.active = armature
    out = tmp_path / "tracked.bvh"
    scene.frame_start, scene.frame_end = 1, 7
    assert bpy.ops.export_anim.bvh(filepath=str(out), frame_start=1, frame_end=7) == {"FINISHED"}
    assert bpy.ops.import_anim.bvh(filepath=str(out), frame_start=1, use_fps_scale=False) == {"FINISHED"}
    imported = bpy.context.active_object
    assert imported is not armature and imported.type == "ARMATURE"

    def joints(obj, frame):
        scene.frame_set(frame)
        names = [b.name for b in armature.pose.bones if b.name in obj.pose.bones]
        heads = np.array([obj.matrix_world @ obj.pose.bones[n].head for n in names])
        return heads - heads[0]

    size = np.ptp(joints(armature, 1), axis=0).max()
    imported_size = np.ptp(joints(imported, 1), axis=0).max()
    for frame in (2, 4, 7):
        motion_original = (joints(armature, frame) - joints(armature, 1)) / size
        motion_imported = (joints(imported, frame) - joints(imported, 1)) / imported_size
        assert np.abs(motion_original).max() > 1e-3
        assert np.abs(motion_original - motion_imported).max() < 0.02, frame


def test_undo_restores_the_action_before_tracking(blender, scene_file, tmp_path):
    bpy = blender
    _, blend = scene_file
    scene, armature = _fitted(bpy, blend, tmp_path)
    before = {k: v.copy() for k, v in _pose_keys(armature).items()}
    window = bpy.context.window_manager.windows[0]
    with bpy.context.temp_override(window=window, area=window.screen.areas[0]):  # undo needs a window
        bpy.ops.ed.undo_push(message="before tracking")
        assert bpy.ops.contour_mocap.track_forward(frame_count=4) == {"FINISHED"}
        assert _keyed_frames(_pose_keys(armature)) == [1, 2, 3, 4, 5]
        # the push the UI makes after an operator with bl_options UNDO finishes (scripts do not)
        bpy.ops.ed.undo_push(message="Track Forward")
        bpy.ops.ed.undo()
    armature = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    after = _pose_keys(armature)
    assert after.keys() == before.keys()
    for channel in before:
        assert np.array_equal(after[channel], before[channel]), channel


def test_track_forward_follows_joint_pins_on_later_frames(blender, scene_file, tmp_path):
    """A clip track named after a bone with markers on tracked frames pins that joint there (the
    artist's fix for a paw the silhouette cannot place); Use Joint Pins off ignores it."""
    from contour_mocap.core.fit import joints_of
    from contour_mocap.core.skeleton import forward_kinematics
    from contour_mocap.operators import capture, rig_bridge

    bpy = blender
    dataset = scene_file[0]
    errors = {}
    for use_pins in (False, True):
        scene, armature = _fitted(bpy, scene_file[1], tmp_path / str(use_pins))
        scene_capture = capture.gather(bpy.context)
        model = scene_capture.model
        bone = "lforepaw"
        world = forward_kinematics(model.skeleton, rig_bridge.pose_basis(armature, model.skeleton),
                                   root=model.armature_matrix)
        start, _ = joints_of(model, world, scene_capture.projection(1))
        # the marker: 12 px ahead of where the fitted paw is, on frames 2-5
        target = start[model.skeleton.index(bone)] + (12.0, 0.0)
        clip = scene.active_clip
        track = clip.tracking.tracks.new(name=bone, frame=2)
        for frame in range(2, 6):
            track.markers.insert_frame(frame, co=(target[0] / SIZE[0], 1.0 - target[1] / SIZE[1]))
        scene.frame_set(1)
        assert bpy.ops.contour_mocap.track_forward(frame_count=4, use_pins=use_pins) == {"FINISHED"}
        found = []
        for frame in range(2, 6):
            scene.frame_set(frame)
            world = forward_kinematics(model.skeleton, rig_bridge.pose_basis(armature, model.skeleton),
                                       root=model.armature_matrix)
            heads, _ = joints_of(model, world, scene_capture.projection(frame))
            found.append(np.linalg.norm(heads[model.skeleton.index(bone)] - target))
        errors[use_pins] = np.array(found)
    print("pinned paw off its marker (px): pins off", np.round(errors[False], 2), "on", np.round(errors[True], 2))
    assert errors[True].max() < 4.0
    assert errors[True].mean() < 0.5 * errors[False].mean()
