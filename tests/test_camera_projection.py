"""Projection oracle: P_f from the bridge equals Blender's own `world_to_camera_view`, scaled to
pixels (origin top-left), within 0.01 px, for fixed, keyed and solver-driven cameras, with
lens shift, non-square pixels and every sensor fit."""

import numpy as np
import pytest

from test_camera_solve import FRAMES, HEIGHT, WIDTH, fixed_keyframes, ground_truth_tracks

from contour_mocap.core.tracks import write_tracks_csv

TOLERANCE = 0.01  # px

# (sensor_fit, resolution, percentage, pixel aspect x/y, shift x/y)
VARIANTS = [
    ("AUTO", (640, 360), 100, (1.0, 1.0), (0.0, 0.0)),
    ("AUTO", (360, 640), 100, (1.0, 1.0), (0.08, -0.05)),
    ("AUTO", (640, 480), 50, (1.0, 1.6), (-0.1, 0.04)),
    ("HORIZONTAL", (640, 360), 100, (2.0, 1.0), (0.12, 0.07)),
    ("HORIZONTAL", (300, 500), 100, (1.0, 1.0), (0.0, -0.1)),
    ("VERTICAL", (640, 360), 100, (1.0, 1.3), (0.05, 0.05)),
    ("VERTICAL", (400, 400), 200, (1.5, 1.0), (-0.06, 0.0)),
]


def blender_pixels(bpy, camera, points):
    """Blender's view coordinates (0..1 from the bottom-left) of points, as top-left pixels."""
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector
    from contour_mocap.operators.camera_bridge import render_size
    scene = bpy.context.scene
    width, height = render_size(scene)
    view = np.array([world_to_camera_view(scene, camera, Vector(p))[:2] for p in points])
    return np.column_stack((view[:, 0] * width, (1.0 - view[:, 1]) * height))


def points_in_view(camera_matrix, count=60, seed=0):
    """World points spread through the camera's view, 2 to 30 m in front of it."""
    rng = np.random.default_rng(seed)
    local = np.column_stack((rng.uniform(-0.6, 0.6, count), rng.uniform(-0.4, 0.4, count), -np.ones(count)))
    local *= rng.uniform(2.0, 30.0, (count, 1))
    m = np.array(camera_matrix)
    return local @ m[:3, :3].T + m[:3, 3]


def assert_matches_blender(bpy, camera, frame, points):
    from contour_mocap.operators.camera_bridge import camera_for_frame, projection_for_frame
    scene = bpy.context.scene
    current = scene.frame_current
    P = projection_for_frame(scene, camera, frame)
    projected = camera_for_frame(scene, camera, frame).project(points)
    assert scene.frame_current == current  # the bridge puts the scene back on its frame
    scene.frame_set(frame)
    expected = blender_pixels(bpy, camera, points)
    homogeneous = np.column_stack((points, np.ones(len(points)))) @ P.T
    assert P.shape == (3, 4)
    assert np.abs(homogeneous[:, :2] / homogeneous[:, 2:] - expected).max() < TOLERANCE
    assert np.abs(projected - expected).max() < TOLERANCE


def apply_variant(bpy, camera, variant):
    fit, (rx, ry), percentage, (ax, ay), (sx, sy) = variant
    render = bpy.context.scene.render
    render.resolution_x, render.resolution_y, render.resolution_percentage = rx, ry, percentage
    render.pixel_aspect_x, render.pixel_aspect_y = ax, ay
    cam = camera.data
    cam.sensor_fit, cam.sensor_height = fit, 18.0
    cam.shift_x, cam.shift_y = sx, sy


@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: f"{v[0]}-{v[1][0]}x{v[1][1]}-{v[3]}-{v[4]}")
def test_fixed_camera(blender, variant):
    bpy = blender
    assert bpy.ops.contour_mocap.set_fixed_camera(focal_length=42.0, sensor_width=32.0, location=(1.0, -6.0, 2.0),
                                                   rotation=(1.2, 0.1, 0.3)) == {'FINISHED'}
    camera = bpy.context.scene.camera
    assert camera.data.lens == pytest.approx(42.0) and not camera.constraints
    apply_variant(bpy, camera, variant)
    points = points_in_view(camera.matrix_world)
    for frame in (1, 57):
        assert_matches_blender(bpy, camera, frame, points)


@pytest.mark.parametrize("variant", VARIANTS[::2], ids=lambda v: f"{v[0]}-{v[1][0]}x{v[1][1]}")
def test_keyed_camera(blender, variant):
    bpy = blender
    scene = bpy.context.scene
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(camera)
    scene.camera = camera
    apply_variant(bpy, camera, variant)
    keys = {1: ((0, -8, 1.5), (1.4, 0.0, 0.0), 30.0), 12: ((2, -7, 2.5), (1.2, 0.1, 0.4), 55.0),
            25: ((-1, -5, 1.0), (1.5, -0.1, -0.3), 24.0)}
    for frame, (location, rotation, lens) in keys.items():
        camera.location, camera.rotation_euler, camera.data.lens = location, rotation, lens
        camera.keyframe_insert("location", frame=frame)
        camera.keyframe_insert("rotation_euler", frame=frame)
        camera.data.keyframe_insert("lens", frame=frame)
    scene.frame_set(3)
    for frame in (1, 7, 12, 19, 25):
        scene.frame_set(frame)
        points = points_in_view(camera.matrix_world, seed=frame)
        scene.frame_set(3)
        assert_matches_blender(bpy, camera, frame, points)


@pytest.fixture
def solved_blank_clip(blender, tmp_path):
    """A clip of blank frames solved from ground-truth tracks, then set up: a solver-driven camera."""
    import cv2
    bpy = blender
    for frame in range(1, FRAMES + 1):
        cv2.imwrite(str(tmp_path / f"blank_{frame:04d}.png"), np.zeros((HEIGHT, WIDTH, 3), np.uint8))
    clip = bpy.data.movieclips.load(str(tmp_path / "blank_0001.png"))
    bpy.context.scene.active_clip = clip
    write_tracks_csv(tmp_path / "tracks.csv", ground_truth_tracks())
    fixed_keyframes(bpy)
    assert bpy.ops.contour_mocap.import_tracks(filepath=str(tmp_path / "tracks.csv")) == {'FINISHED'}
    assert bpy.ops.contour_mocap.setup_scene() == {'FINISHED'}
    return bpy


@pytest.mark.parametrize("variant", [None] + VARIANTS[1::2], ids=lambda v: "as-set-up" if v is None else v[0])
def test_solver_driven_camera(solved_blank_clip, variant):
    bpy = solved_blank_clip
    scene = bpy.context.scene
    camera = scene.camera
    assert [c.type for c in camera.constraints] == ['CAMERA_SOLVER']
    if variant is not None:
        apply_variant(bpy, camera, variant)
    for frame in (1, 17, FRAMES):
        scene.frame_set(frame)
        assert_matches_blender(bpy, camera, frame, points_in_view(camera.matrix_world, seed=frame))


def test_solver_camera_carries_the_clip_distortion_and_a_fixed_one_none(solved_blank_clip):
    from contour_mocap.operators.camera_bridge import intrinsics_for_frame
    bpy = solved_blank_clip
    scene = bpy.context.scene
    tracking_camera = scene.active_clip.tracking.camera
    tracking_camera.distortion_model = 'BROWN'
    tracking_camera.brown_k1, tracking_camera.brown_p2 = -0.05, 0.001
    distortion = intrinsics_for_frame(scene, scene.camera, 5).distortion
    assert (distortion.model, distortion.k1, distortion.p2) == ('BROWN', pytest.approx(-0.05), pytest.approx(0.001))
    bpy.ops.contour_mocap.set_fixed_camera(focal_length=35.0)
    assert intrinsics_for_frame(scene, scene.camera, 5).distortion.is_identity
