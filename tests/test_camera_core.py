"""Core camera model (no bpy): conventions, projection and back-projection, lens distortion,
the similarity fit and the subject frame. Blender's own projection is the oracle in
test_camera_projection.py; here OpenCV and closed forms are."""

import cv2
import numpy as np
import pytest

from contour_mocap.core.camera import (BLENDER_TO_CV, Distortion, FrameCamera, Intrinsics, blender_lens_and_shift,
                                       clip_from_pixels, intrinsics_from_blender, intrinsics_from_tracking,
                                       pixels_from_clip, reprojection_errors)
from contour_mocap.core.errors import InputError
from contour_mocap.core.similarity import apply_similarity, similarity_fit
from contour_mocap.core.subject_frame import SubjectFrame, ground_from_points

W, H = 640, 360


def rotation(rx, ry, rz):
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    return (np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]]) @ np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
            @ np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]]))


def a_camera(distortion=Distortion(), pixel_aspect=1.0):
    m = np.eye(4)
    m[:3, :3] = rotation(1.3, 0.1, 0.4)
    m[:3, 3] = (1.0, -6.0, 2.0)
    return FrameCamera(Intrinsics(W, H, 520.0, 330.5, 171.25, pixel_aspect, distortion), m)


def points_ahead(camera, n=200, seed=0):
    rng = np.random.default_rng(seed)
    local = np.column_stack((rng.uniform(-0.5, 0.5, n), rng.uniform(-0.3, 0.3, n), -np.ones(n)))
    local *= rng.uniform(1.0, 25.0, (n, 1))
    m = camera.camera_to_world
    return local @ m[:3, :3].T + m[:3, 3]


def test_clip_coordinates_are_bottom_left_and_pixels_top_left():
    # The top-left pixel's centre, and the bottom-right image corner.
    np.testing.assert_allclose(clip_from_pixels([(0.5, 0.5), (W, H)], W, H), [(0.5 / W, 1 - 0.5 / H), (1, 0)])
    xy = np.random.default_rng(1).uniform(0, 1, (20, 2))
    np.testing.assert_allclose(clip_from_pixels(pixels_from_clip(xy, W, H), W, H), xy)


def test_camera_looks_down_minus_z_with_y_up():
    cam = FrameCamera(Intrinsics(W, H, 500.0, W / 2, H / 2), np.eye(4))
    centre, up, right = cam.project([(0, 0, -5), (0, 1, -5), (1, 0, -5)])
    np.testing.assert_allclose(centre, (W / 2, H / 2))
    assert up[1] < H / 2 and right[0] > W / 2
    assert cam.depth([(0, 0, -5)])[0] == pytest.approx(5.0)
    np.testing.assert_allclose(BLENDER_TO_CV @ (0, 0, -1), (0, 0, 1))


def test_projection_matrix_equals_project_and_back_project_inverts_it():
    cam = a_camera(pixel_aspect=1.3)
    points = points_ahead(cam)
    h = np.column_stack((points, np.ones(len(points)))) @ cam.projection.T
    np.testing.assert_allclose(h[:, :2] / h[:, 2:], cam.project(points), atol=1e-9)
    np.testing.assert_allclose(cam.back_project(cam.project(points), cam.depth(points)), points, atol=1e-9)
    # Rays from the centre through each pixel pass through its point.
    rays = cam.rays(cam.project(points))
    to_points = points - cam.centre
    np.testing.assert_allclose(rays, to_points / np.linalg.norm(to_points, axis=1, keepdims=True), atol=1e-12)
    assert reprojection_errors(cam, points, cam.project(points)).max() < 1e-9


def test_scale_on_the_camera_object_is_ignored_as_blender_does():
    cam = a_camera()
    scaled = cam.camera_to_world.copy()
    scaled[:3, :3] *= (2.0, 0.5, 3.0)
    points = points_ahead(cam, 20)
    np.testing.assert_allclose(FrameCamera(cam.intrinsics, scaled).project(points), cam.project(points), atol=1e-9)


def test_intersect_plane_finds_the_ground_point():
    cam = a_camera()
    ground = np.column_stack((np.random.default_rng(2).uniform(-3, 3, (30, 2)), np.zeros(30)))
    ahead = cam.depth(ground) > 0
    hit = cam.intersect_plane(cam.project(ground[ahead]), (0, 0, 0), (0, 0, 1))
    np.testing.assert_allclose(hit, ground[ahead], atol=1e-9)
    # A ray parallel to the plane, and a plane behind the camera, are missed.
    level = FrameCamera(Intrinsics(W, H, 500.0, W / 2, H / 2), np.array(
        [[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 2.0], [0, 0, 0, 1]], dtype=float))  # looks along +Y at z = 2
    assert np.isnan(level.intersect_plane([(W / 2, H / 2)], (0, 0, 0), (0, 0, 1))).all()
    assert np.isnan(level.intersect_plane([(W / 2, H / 2)], (0, -5, 0), (0, 1, 0))).all()


@pytest.mark.parametrize("fit", ["AUTO", "HORIZONTAL", "VERTICAL"])
@pytest.mark.parametrize("size", [(640, 360), (360, 640)])
def test_blender_lens_and_shift_inverts_intrinsics_from_blender(fit, size):
    intr = intrinsics_from_blender(lens=42.0, sensor_width=36.0, sensor_height=24.0, sensor_fit=fit, shift_x=0.07,
                                   shift_y=-0.04, width=size[0], height=size[1], pixel_aspect_x=1.5)
    assert blender_lens_and_shift(intr, sensor_width=36.0, sensor_height=24.0, sensor_fit=fit) == \
        pytest.approx((42.0, 0.07, -0.04))


def test_tracking_principal_point_is_flipped_to_top_left():
    intr = intrinsics_from_tracking(focal_pixels=600.0, principal_point_pixels=(300.0, 100.0), pixel_aspect=1.0,
                                    width=W, height=H)
    assert (intr.cx, intr.cy) == (300.0, H - 100.0)


MODELS = [Distortion("POLYNOMIAL", k1=-0.12, k2=0.03, k3=-0.004),
          Distortion("DIVISION", k1=-0.1, k2=0.02),
          Distortion("NUKE", k1=-0.08, k2=0.01),
          Distortion("BROWN", k1=-0.1, k2=0.02, k3=-0.003, k4=0.0004, p1=0.002, p2=-0.0015)]


@pytest.mark.parametrize("distortion", MODELS, ids=lambda d: d.model)
def test_distortion_is_undone_exactly(distortion):
    cam = a_camera(distortion, pixel_aspect=1.2)
    points = points_ahead(cam)
    pixels = cam.project(points)
    linear = a_camera(pixel_aspect=1.2).project(points)
    assert np.abs(pixels - linear).max() > 1.0  # the model really moves the image
    np.testing.assert_allclose(cam.back_project(pixels, cam.depth(points)), points, atol=1e-6)


def test_polynomial_matches_opencv():
    d = MODELS[0]
    cam = a_camera(d)
    points = points_ahead(cam)
    rt = cam.world_to_camera
    rvec = cv2.Rodrigues(rt[:, :3])[0]
    expected = cv2.projectPoints(points, rvec, rt[:, 3], cam.intrinsics.K, np.array([d.k1, d.k2, 0, 0, d.k3]))[0]
    np.testing.assert_allclose(cam.project(points), expected.reshape(-1, 2), atol=1e-6)


def test_brown_matches_opencv_with_blenders_y_up_tangential_terms():
    # libmv's Brown terms act on y-up coordinates; in OpenCV's y-down frame that is p1' = -p2, p2' = p1.
    d = Distortion("BROWN", k1=-0.1, k2=0.02, k3=-0.003, p1=0.002, p2=-0.0015)
    cam = a_camera(d)
    points = points_ahead(cam)
    rt = cam.world_to_camera
    rvec = cv2.Rodrigues(rt[:, :3])[0]
    coeffs = np.array([d.k1, d.k2, -d.p2, d.p1, d.k3])
    expected = cv2.projectPoints(points, rvec, rt[:, 3], cam.intrinsics.K, coeffs)[0]
    np.testing.assert_allclose(cam.project(points), expected.reshape(-1, 2), atol=1e-6)


def test_nuke_and_division_radii_follow_their_definitions():
    intr = Intrinsics(W, H, 500.0, W / 2, H / 2, distortion=Distortion("NUKE", k1=-0.08, k2=0.01))
    half = W / 2  # Nuke measures radii in half the longer image side
    rd = 0.8
    xu = rd / (1 - 0.08 * rd ** 2 + 0.01 * rd ** 4)
    np.testing.assert_allclose(intr.to_normalized([(W / 2 + rd * half, H / 2)]), [(xu * half / 500.0, 0.0)])
    div = Intrinsics(W, H, 500.0, W / 2, H / 2, distortion=Distortion("DIVISION", k1=-0.1, k2=0.02))
    x = 0.5
    np.testing.assert_allclose(div.to_pixels([(x, 0.0)]), [(W / 2 + 500.0 * x / (1 - 0.1 * x * x + 0.02 * x ** 4), H / 2)])


def test_unknown_distortion_model_is_an_input_error():
    with pytest.raises(InputError, match="distortion model"):
        Distortion("FISHEYE")


def test_similarity_fit_recovers_a_similarity_and_never_reflects():
    rng = np.random.default_rng(4)
    source = rng.normal(size=(40, 3))
    rot = rotation(0.3, -1.1, 2.0)
    target = apply_similarity(2.5, rot, (1.0, -2.0, 0.5), source)
    scale, r, t = similarity_fit(source, target)
    assert scale == pytest.approx(2.5)
    np.testing.assert_allclose(r, rot, atol=1e-9)
    np.testing.assert_allclose(t, (1.0, -2.0, 0.5), atol=1e-9)
    mirrored = target * (1, 1, -1)
    _, r, _ = similarity_fit(source, mirrored)
    assert np.linalg.det(r) == pytest.approx(1.0)
    with pytest.raises(InputError):
        similarity_fit(source[:2], target[:2])


def test_subject_frame_motions_stay_in_the_motion_plane():
    m = np.eye(4)
    m[:3, :3] = rotation(np.pi / 2, 0.0, 0.3) * 2.0  # the empty's scale does not matter
    m[:3, 3] = (1.0, 2.0, 0.0)
    frame = SubjectFrame.from_matrix(m)
    np.testing.assert_allclose(frame.axes.T @ frame.axes, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(frame.axes[:, 1], (0, 0, 1), atol=1e-12)  # y is up: world Z here
    points = frame.to_world(np.random.default_rng(5).normal(size=(10, 3)))
    motion = frame.in_plane_motion(0.7, 0.4, -0.2)
    moved = points @ motion[:3, :3].T + motion[:3, 3]
    before, after = frame.to_local(points), frame.to_local(moved)
    np.testing.assert_allclose(after[:, 2], before[:, 2], atol=1e-12)  # nothing leaves its plane
    c, s = np.cos(0.7), np.sin(0.7)
    expected_xy = before[:, :2] @ np.array([[c, -s], [s, c]]).T + (0.4, -0.2)
    np.testing.assert_allclose(after[:, :2], expected_xy, atol=1e-12)


def test_ground_from_three_points():
    points = np.array([(0.0, 0.0, 1.0), (2.0, 0.0, 1.0), (0.0, 3.0, 1.0)])
    frame = ground_from_points(points, toward=(0, 0, 10), travel=(1, 1, 5))
    np.testing.assert_allclose(frame.axes[:, 1], (0, 0, 1), atol=1e-12)  # up, toward the camera
    np.testing.assert_allclose(frame.axes[:, 0], np.array((1, 1, 0)) / np.sqrt(2), atol=1e-12)
    np.testing.assert_allclose(frame.to_local(points)[:, 1], 0.0, atol=1e-12)
    below = ground_from_points(points, toward=(0, 0, -10), travel=(1, 0, 0))
    np.testing.assert_allclose(below.axes[:, 1], (0, 0, -1), atol=1e-12)
    with pytest.raises(InputError, match="one line"):
        ground_from_points([(0, 0, 0), (1, 1, 1), (2, 2, 2)], (0, 0, 1), (1, 0, 0))
