"""A Blender capture scene for a benchmark dataset, built through the extension's operators as an
artist would: the footage as the active clip, the camera, Set Up Capture Scene, the Subject
Plane, the reference model, and the first frame's mask as a Blender Mask datablock from which
Segment Subject propagates.

Camera: 'solve' runs Solve Camera on the footage and aligns the dataset's Subject Plane into the
solve's frame by the similarity between solved and true camera centres (standing in for the
artist lining the plane up by eye); 'known' keys the dataset's own camera, which is what a fixed
or imported camera gives.
"""

import time
from pathlib import Path

import bpy
import cv2
import numpy as np
from mathutils import Matrix

from contour_mocap.core.camera import blender_lens_and_shift
from contour_mocap.core.errors import InputError
from contour_mocap.commands.blend_session import run_operator
from contour_mocap.core.segment_cache import MaskCache
from contour_mocap.core.similarity import similarity_fit
from contour_mocap.operators.segment import cache_folder
from contour_mocap.operators.segment_bridge import clip_source

from .datasets.contract import Dataset


def _load_clip(scene, dataset):
    first = Path(dataset.image_path(0))
    clip = bpy.data.movieclips.load(str(first))
    clip.frame_start = 1
    scene.active_clip = clip
    scene.frame_start, scene.frame_end = 1, len(dataset)
    scene.render.resolution_x, scene.render.resolution_y = dataset.size
    scene.render.resolution_percentage = 100
    scene.render.fps = int(dataset.meta.get("fps", 24))
    return clip


def _known_camera(scene, dataset):
    cameras = dataset.cameras()
    intrinsics = cameras[0].intrinsics
    data = bpy.data.cameras.new("Camera")
    data.sensor_fit = "HORIZONTAL"
    data.sensor_width = 36.0
    lens, shift_x, shift_y = blender_lens_and_shift(intrinsics, sensor_width=36.0)
    data.lens, data.shift_x, data.shift_y = lens, shift_x, shift_y
    camera = bpy.data.objects.new("Camera", data)
    scene.collection.objects.link(camera)
    scene.camera = camera
    for frame, frame_camera in enumerate(cameras, start=1):
        camera.matrix_world = Matrix(np.asarray(frame_camera.camera_to_world).tolist())
        camera.keyframe_insert("location", frame=frame)
        camera.keyframe_insert("rotation_euler", frame=frame)
    return np.eye(4)


def _solved_camera(context, dataset):
    """Solve, then the similarity taking the dataset's world into the solve's world."""
    scene = context.scene
    settings = scene.contour_mocap_camera
    settings.auto_keyframes = False   # two frames a third of the clip apart have parallax on an arc
    settings.keyframe_a, settings.keyframe_b = 1, max(2, len(dataset) // 3)
    settings.feature_spacing, settings.detect_threshold = 30, 0.005   # dense: the subject's share is left out
    run_operator(bpy.ops.contour_mocap.solve_camera)
    truth = np.array([np.asarray(c.camera_to_world)[:3, 3] for c in dataset.cameras()])
    reconstruction = scene.active_clip.tracking.reconstruction
    solved = {c.frame: np.array(c.matrix)[:3, 3] for c in reconstruction.cameras}
    frames = sorted(f for f in solved if 1 <= f <= len(truth))
    scale, rotation, translation = similarity_fit(truth[[f - 1 for f in frames]], np.array([solved[f] for f in frames]))
    transform = np.eye(4)
    transform[:3, :3] = scale * rotation
    transform[:3, 3] = translation
    return transform


def mask_datablock(mask, size, name="Subject"):
    """A Blender Mask datablock outlining every region of a bool array, one spline each (vector
    handles): a pole in front of the animal splits its mask, and the artist outlines each part
    (dog-agility's first mask is three pieces, the largest two thirds of the dog)."""
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    contours = [c for c in contours if len(c) >= 3]
    if not contours:
        raise InputError("the first frame's mask is empty")
    width, height = size
    datablock = bpy.data.masks.new(name)
    layer = datablock.layers.new(name="Subject")
    for contour in contours:
        outline = contour.reshape(-1, 2).astype(np.float64)
        normalized = np.column_stack([(outline[:, 0] + 0.5) / width, 1.0 - (outline[:, 1] + 0.5) / height])
        if width > height:   # Blender squeezes mask y by the frame's aspect
            normalized[:, 1] = (normalized[:, 1] - 0.5) * height / width + 0.5
        elif height > width:
            normalized[:, 0] = (normalized[:, 0] - 0.5) * width / height + 0.5
        spline = layer.splines.new()
        spline.use_cyclic = True
        spline.points.add(len(normalized) - 1)
        for point, co in zip(spline.points, normalized):
            point.handle_type = "VECTOR"
            point.co = co
            point.handle_left = co
            point.handle_right = co
    return datablock


def _segment(scene, clip, dataset, segment_from, segment_settings):
    """Segment Subject from the ground-truth mask of frame `segment_from` (default: the initial
    frame) into the cache beside the saved .blend, its settings (`work_scale`, `seed`,
    `refine_band`, ...) set from `segment_settings` where a value is given (the operator's
    own elsewhere); returns the seconds it took."""
    first = dataset.initial_frame if segment_from is None else segment_from
    settings = clip.contour_mocap_segment
    for name, value in (segment_settings or {}).items():
        if value is not None:
            setattr(settings, name, value)
    settings.init_source = "MASK"
    settings.mask = mask_datablock(dataset.read_mask(first), dataset.size)
    settings.frame_start = first + 1
    started = time.perf_counter()
    run_operator(bpy.ops.contour_mocap.segment)
    return time.perf_counter() - started


def _use_true_masks(clip, dataset):
    """Every segmented frame's cached mask replaced by the dataset's ground truth, so that what
    follows (fit, tracking) sees perfect masks: what the masks cost the tracker
    (docs/tracker_beyond.md, seventeenth session)."""
    cache = MaskCache(cache_folder(clip, clip.contour_mocap_segment))
    cache.begin()
    for index, name in enumerate(clip_source(clip).names):
        if cache.has(name):
            cache.stage(name, dataset.read_mask(index))
    cache.commit()


def build(dataset_dir, blend_path, *, camera="known", reference="default_dog", segment_from=None,
          segment_settings=None, true_masks=False):
    """Build and save the capture scene, segmented from the ground-truth mask of frame
    `segment_from` (default: the initial frame) with Segment Subject's properties set from
    `segment_settings` ({name: value}, None for its own); returns (armature, segmentation
    seconds). With `true_masks` the segmentation's masks are then replaced by the ground truth
    (a solved camera is still solved around the segmented ones)."""
    dataset = Dataset.open(dataset_dir)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if not hasattr(bpy.types, "CONTOUR_MOCAP_OT_fit_initial_pose"):
        import contour_mocap
        contour_mocap.register()
    context = bpy.context
    scene = context.scene
    clip = _load_clip(scene, dataset)
    seconds = None
    if camera == "solve":   # the solve leaves out tracks on the segmented subject: segment first
        bpy.ops.wm.save_as_mainfile(filepath=str(blend_path))
        seconds = _segment(scene, clip, dataset, segment_from, segment_settings)
    world_to_scene = _known_camera(scene, dataset) if camera == "known" else _solved_camera(context, dataset)
    run_operator(bpy.ops.contour_mocap.setup_scene, follow_solve=(camera == "solve"))
    plane = scene.contour_mocap_camera.subject_plane
    subject = world_to_scene @ np.asarray(dataset.subject_frame().matrix)
    subject[:3, :3] /= np.linalg.norm(subject[:3, :3], axis=0)
    plane.matrix_world = Matrix(subject.tolist())

    if reference == "default_dog":
        run_operator(bpy.ops.contour_mocap.add_default_dog)
    else:
        bpy.ops.import_scene.gltf(filepath=str(reference))
        armature = next(o for o in scene.objects if o.type == "ARMATURE")
        armature.animation_data_clear()   # the rig's own actions are not the artist's keys
        for pose_bone in armature.pose.bones:
            pose_bone.matrix_basis.identity()
        context.view_layer.objects.active = armature
        run_operator(bpy.ops.contour_mocap.make_reference_model)
    armature = context.active_object
    bpy.ops.wm.save_as_mainfile(filepath=str(blend_path))
    if seconds is None:
        seconds = _segment(scene, clip, dataset, segment_from, segment_settings)
    if true_masks:
        _use_true_masks(clip, dataset)
    scene.frame_set(dataset.initial_frame + 1)
    bpy.ops.wm.save_as_mainfile(filepath=str(blend_path))
    return armature, seconds
