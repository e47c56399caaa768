"""The one way the rest of the extension gets a frame's camera: core arrays from Blender data.

`projection_for_frame(scene, camera, frame)` gives P_f (3x4, pixels, origin top-left) of any
camera object on any frame, whatever drives it (Camera Solver constraint, keys, a fixed pose):
it evaluates the scene at that frame and reads the evaluated camera, so Blender stays the
authority. Pixels are those of the scene's render size (Set Up Capture Scene makes it the clip's).
"""

import bpy
import numpy as np

from ..core.camera import Distortion, FrameCamera, NO_DISTORTION, intrinsics_from_blender, intrinsics_from_tracking
from ..core.errors import InputError
from ..core.subject_frame import SubjectFrame


def render_size(scene):
    """(width, height) in pixels of the scene's render output."""
    r = scene.render
    scale = r.resolution_percentage / 100.0
    return max(1, round(r.resolution_x * scale)), max(1, round(r.resolution_y * scale))


def clip_distortion(clip):
    """The lens distortion Blender's tracker uses for this clip."""
    cam = clip.tracking.camera
    model = cam.distortion_model
    if model == "POLYNOMIAL":
        return Distortion(model, k1=cam.k1, k2=cam.k2, k3=cam.k3)
    if model == "DIVISION":
        return Distortion(model, k1=cam.division_k1, k2=cam.division_k2)
    if model == "NUKE":
        return Distortion(model, k1=cam.nuke_k1, k2=cam.nuke_k2)
    return Distortion(model, k1=cam.brown_k1, k2=cam.brown_k2, k3=cam.brown_k3, k4=cam.brown_k4,
                      p1=cam.brown_p1, p2=cam.brown_p2)


def clip_intrinsics(clip):
    """Intrinsics of the clip's tracking camera (focal, principal point, distortion), clip pixels."""
    cam = clip.tracking.camera
    width, height = clip.size
    return intrinsics_from_tracking(focal_pixels=cam.focal_length_pixels,
                                    principal_point_pixels=tuple(cam.principal_point_pixels),
                                    pixel_aspect=cam.pixel_aspect, width=width, height=height,
                                    distortion=clip_distortion(clip))


def solver_clip(scene, camera):
    """The clip whose solve drives this camera through an enabled Camera Solver constraint, or None."""
    for con in camera.constraints:
        if con.type == "CAMERA_SOLVER" and con.enabled and con.influence > 0:
            return scene.active_clip if con.use_active_clip else con.clip
    return None


def _intrinsics(scene, camera_eval, distortion):
    cam = camera_eval.data
    if cam.type != "PERSP":
        raise InputError(f"camera {camera_eval.name!r} is {cam.type.lower()}; only perspective cameras are supported")
    width, height = render_size(scene)
    r = scene.render
    return intrinsics_from_blender(lens=cam.lens, sensor_width=cam.sensor_width, sensor_height=cam.sensor_height,
                                   sensor_fit=cam.sensor_fit, shift_x=cam.shift_x, shift_y=cam.shift_y,
                                   width=width, height=height, pixel_aspect_x=r.pixel_aspect_x,
                                   pixel_aspect_y=r.pixel_aspect_y, distortion=distortion)


def _depsgraph(scene):
    if bpy.context.scene == scene:
        return bpy.context.evaluated_depsgraph_get()
    return scene.view_layers[0].depsgraph


def cameras_for_frames(scene, camera, frames):
    """FrameCamera (core) of `camera` on each scene frame; the scene's current frame is restored.

    The distortion is that of the clip solving the camera (none for keyed or fixed cameras).
    """
    _check_camera(camera)   # before any frame changes
    current = (scene.frame_current, scene.frame_subframe)
    result = []
    try:
        for frame in frames:
            scene.frame_set(int(frame))
            result.append(camera_now(scene, camera, _depsgraph(scene)))
    finally:
        scene.frame_set(current[0], subframe=current[1])
    return result


def _check_camera(camera):
    if camera is None or camera.type != "CAMERA":
        raise InputError("there is no scene camera: run Set Up Capture Scene or Set Fixed Camera")


def camera_now(scene, camera, depsgraph):
    """FrameCamera of `camera` as `depsgraph` evaluates it now, without changing frames (what a
    draw handler may call)."""
    _check_camera(camera)
    clip = solver_clip(scene, camera)
    distortion = clip_distortion(clip) if clip is not None else NO_DISTORTION
    evaluated = camera.evaluated_get(depsgraph)
    return FrameCamera(_intrinsics(scene, evaluated, distortion), np.array(evaluated.matrix_world, dtype=float))


def camera_for_frame(scene, camera, frame):
    """FrameCamera (intrinsics + pose; project, back-project) of one scene frame."""
    return cameras_for_frames(scene, camera, [frame])[0]


def projection_for_frame(scene, camera, frame):
    """P_f: (3, 4) numpy array, homogeneous world point -> homogeneous pixel (origin top-left)."""
    return camera_for_frame(scene, camera, frame).projection


def intrinsics_for_frame(scene, camera, frame):
    """core.camera.Intrinsics of one scene frame (focal length may be animated)."""
    return camera_for_frame(scene, camera, frame).intrinsics


def subject_frame(scene):
    """core SubjectFrame from the scene's Subject Plane empty (see Set Up Capture Scene)."""
    settings = getattr(scene, "contour_mocap_camera", None)
    plane = settings.subject_plane if settings is not None else None
    if plane is None:
        raise InputError("there is no Subject Plane: run Set Up Capture Scene")
    return SubjectFrame.from_matrix(np.array(plane.matrix_world, dtype=float))
