"""Camera and scene: solve the active clip with Blender's tracker, import tracks, set a fixed
camera, and set up the capture scene (solved camera, clip background, Subject Plane).

Solving works on a copy of the clip that replaces the original only when the solve succeeds,
so a failure leaves the clip, and the scene settings the solver touches, as they were.
The plain functions (`solve_clip`, `import_tracks`, `setup_scene`) are what the operators and
the headless `solve` command call.
"""

import math
from contextlib import contextmanager

import bpy
import cv2
import numpy as np
from mathutils import Matrix
from bpy.props import BoolProperty, FloatProperty, FloatVectorProperty, IntProperty, PointerProperty, StringProperty

from ..core.camera import blender_lens_and_shift, clip_from_pixels
from ..core.errors import ContourMocapError, InputError
from ..core.subject_frame import SubjectFrame, ground_from_points
from ..core.segment_cache import MaskCache
from ..core.tracks import read_tracks
from . import polls
from .camera_bridge import clip_intrinsics
from .segment import cache_folder
from .segment_bridge import clip_index, clip_source

SUBJECT_PLANE_NAME = "Subject Plane"
MIN_SOLVE_TRACKS = 8  # libmv needs 8 tracks common to both keyframes
CLEAN_STEPS = (4.0, 1.0, 0.5)  # px: one aggressive clean deletes good tracks with the bad ones


class CONTOUR_MOCAP_PG_camera(bpy.types.PropertyGroup):
    """Camera solve settings of a scene (scene.contour_mocap_camera)."""

    tripod: BoolProperty(name="Tripod", description="The camera only rotates (no parallax)", default=False)
    refine_focal: BoolProperty(name="Refine Focal Length", default=True,
                               description="Let the solver refine the focal length; off when it is known")
    focal_length: FloatProperty(name="Focal Length", description="Known or starting focal length",
                                default=35.0, min=1.0, soft_max=300.0, unit='CAMERA')
    sensor_width: FloatProperty(name="Sensor Width", default=36.0, min=1.0, soft_max=100.0, unit='CAMERA',
                                description="Width of the camera's sensor; with the focal length it fixes the field of view")
    auto_keyframes: BoolProperty(name="Auto Keyframes", default=True,
                                 description="Let Blender choose the two keyframes the solve starts from")
    keyframe_a: IntProperty(name="Keyframe A", default=1, min=1,
                            description="First frame the solve starts from (with Auto Keyframes off)")
    keyframe_b: IntProperty(name="Keyframe B", default=30, min=1,
                            description="Second frame the solve starts from; pick one with clear parallax from A")
    correlation_min: FloatProperty(name="Correlation", default=0.9, min=0.0, max=1.0,
                                   description="Minimum match of a tracked pattern; lower lets drifting tracks in")
    feature_spacing: IntProperty(name="Feature Spacing", default=60, min=5, subtype='PIXEL',
                                 description="Minimum distance between detected features")
    detect_threshold: FloatProperty(name="Detect Threshold", default=0.01, min=0.0001, max=1.0,
                                    description="Corner strength a feature needs (lower finds more)")
    redetect_every: IntProperty(name="Re-detect Every", default=10, min=1,
                                description="Detect new features every this many frames")
    min_track_length: IntProperty(name="Min Track Length", default=10, min=2,
                                  description="Track segments shorter than this are deleted before solving")
    subject_margin: IntProperty(name="Subject Margin", default=12, min=0, subtype='PIXEL',
                                description="With segmentation masks cached, markers within this distance "
                                            "of the subject are left out of the solve (it moves)")
    subject_plane: PointerProperty(name="Subject Plane", type=bpy.types.Object,
                                   description="Empty whose x-z plane is the ground and x-y plane the motion plane")


# --- Clip Editor context ------------------------------------------------------------------------

@contextmanager
def clip_editor(context, clip):
    """A Clip Editor showing `clip`, for bpy.ops.clip.* (which poll False without one, headless too).

    Uses an open Clip Editor if there is one, otherwise turns the largest area of the first window
    into one for the duration and turns it back afterwards.
    """
    window = context.window or context.window_manager.windows[0]
    screen = window.screen
    area = next((a for a in screen.areas if a.type == 'CLIP_EDITOR'), None)
    old_type = None
    if area is None:
        area = max(screen.areas, key=lambda a: a.width * a.height)
        old_type = area.type
        area.type = 'CLIP_EDITOR'
    space = area.spaces.active
    old_clip, old_mode = space.clip, space.mode
    space.clip = clip
    space.mode = 'TRACKING'
    region = next(r for r in area.regions if r.type == 'WINDOW')
    try:
        with context.temp_override(window=window, screen=screen, area=area, region=region, space_data=space,
                                   edit_movieclip=clip, scene=context.scene):
            yield space
    finally:
        space.clip, space.mode = old_clip, old_mode
        if old_type is not None:
            area.type = old_type


def _goto(scene, space, frame):
    """Both the scene and the Clip Editor on `frame`: detection reads the editor's frame."""
    scene.frame_set(frame)
    space.clip_user.frame_current = frame


def _run(op, **kwargs):
    """Call a clip operator, turning its error report into an InputError."""
    try:
        result = op(**kwargs)
    except RuntimeError as error:
        raise InputError(str(error).replace("Error: ", "").strip()) from None
    if 'FINISHED' not in result:
        raise InputError(f"{op.idname_py()} did not run ({', '.join(result)})")


# --- Scene state the solver touches -------------------------------------------------------------

_RENDER_KEYS = ("resolution_x", "resolution_y", "resolution_percentage", "pixel_aspect_x", "pixel_aspect_y")
_CAMERA_KEYS = ("lens", "sensor_width", "sensor_height", "sensor_fit", "shift_x", "shift_y")


def _snapshot(scene):
    camera = scene.camera.data if scene.camera is not None and scene.camera.type == 'CAMERA' else None
    return {
        "frames": (scene.frame_start, scene.frame_end, scene.frame_current),
        "active_clip": scene.active_clip,
        "render": {k: getattr(scene.render, k) for k in _RENDER_KEYS},
        "camera": (camera, {k: getattr(camera, k) for k in _CAMERA_KEYS} if camera else None),
    }


def _restore(scene, snap, frames_only=False):
    scene.frame_start, scene.frame_end, current = snap["frames"]
    scene.frame_set(current)
    if frames_only:
        return
    scene.active_clip = snap["active_clip"]  # Blender's solver sets it to the clip it solved
    for key, value in snap["render"].items():
        setattr(scene.render, key, value)
    camera, values = snap["camera"]
    if camera is not None:
        for key, value in values.items():
            setattr(camera, key, value)


@contextmanager
def clip_transaction(context, clip):
    """Yield a copy of `clip` to work on. On success the copy takes the clip's place (every user
    remapped, same name); on any error the copy is deleted and the scene settings restored."""
    scene = context.scene
    snap = _snapshot(scene)
    work = clip.copy()
    scene.active_clip = work  # a real user before the Clip Editor's extra one; Blender's solver sets it too
    try:
        yield work
    except BaseException:
        _restore(scene, snap)
        bpy.data.movieclips.remove(work)
        raise
    _restore(scene, snap, frames_only=True)
    name = clip.name
    clip.user_remap(work)
    bpy.data.movieclips.remove(clip)
    work.name = name


# --- Tracking and solving -----------------------------------------------------------------------

def _clip_frames(clip):
    return clip.frame_start, clip.frame_start + clip.frame_duration - 1


def _usable_tracks(clip, min_length):
    return [t for t in clip.tracking.tracks
            if sum(1 for m in t.markers if not m.mute) >= min_length]


def detect_and_track(context, clip, settings, space):
    """Detect features every few frames and track each new batch forward and backward.
    Tracks already on the clip are kept; new features on top of them are dropped."""
    scene = context.scene
    tracking = clip.tracking
    ts = tracking.settings
    ts.default_correlation_min = settings.correlation_min
    ts.default_motion_model = 'Perspective'
    first, last = _clip_frames(clip)
    for frame in range(first, last + 1, settings.redetect_every):
        _goto(scene, space, frame)
        before = set(t.name for t in tracking.tracks)
        _run(bpy.ops.clip.detect_features, placement='FRAME', margin=16,
             threshold=settings.detect_threshold, min_distance=settings.feature_spacing)
        new = [t for t in tracking.tracks if t.name not in before]
        _drop_near_existing(clip, new, before, frame, 0.5 * settings.feature_spacing)
        new = [t for t in tracking.tracks if t.name not in before]
        if not new:
            continue
        for track in tracking.tracks:
            track.select = track.name not in before
        _run(bpy.ops.clip.track_markers, backwards=False, sequence=True)
        _goto(scene, space, frame)
        _run(bpy.ops.clip.track_markers, backwards=True, sequence=True)


def _drop_near_existing(clip, new, existing_names, frame, radius):
    """Delete new features within `radius` pixels of a track already followed on this frame."""
    size = np.array(clip.size, dtype=float)
    old = [t.markers.find_frame(frame) for t in clip.tracking.tracks if t.name in existing_names]
    old = np.array([m.co for m in old if m is not None and not m.mute]).reshape(-1, 2) * size
    if not len(old):
        return
    doomed = [t for t in new if np.min(np.linalg.norm(old - np.array(t.markers[0].co) * size, axis=1)) < radius]
    if doomed:
        for track in clip.tracking.tracks:
            track.select = track in doomed
        _run(bpy.ops.clip.delete_track, confirm=False)


def subject_masks(clip):
    """{frame: bool mask} of the clip's cached segmentation (Segment Subject), empty without one."""
    try:
        cache = MaskCache(cache_folder(clip, clip.contour_mocap_segment))
        names = clip_source(clip).names
    except ContourMocapError:
        return {}
    first, last = _clip_frames(clip)
    masks = {}
    for frame in range(first, last + 1):
        index = clip_index(clip, frame)
        if 0 <= index < len(names) and cache.has(names[index]):
            masks[frame] = cache.read(names[index], shape=(clip.size[1], clip.size[0]))
    return masks


def mute_subject_markers(clip, masks, margin):
    """Mute every marker inside the subject's mask grown by `margin` pixels: the subject moves
    against the static scene the solver assumes, so a track on it is an outlier. Returns the count."""
    if not masks:
        return 0
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * margin + 1, 2 * margin + 1))
    grown = {f: cv2.dilate(m.astype(np.uint8), kernel) > 0 for f, m in masks.items()}
    width, height = clip.size
    muted = 0
    for track in clip.tracking.tracks:
        for marker in track.markers:
            mask = grown.get(marker.frame)
            if marker.mute or mask is None:
                continue
            x = min(max(int(marker.co[0] * width), 0), mask.shape[1] - 1)
            y = min(max(int((1.0 - marker.co[1]) * height), 0), mask.shape[0] - 1)
            if mask[y, x]:
                marker.mute = True
                muted += 1
    return muted


def _configure_solver(clip, settings):
    tracking = clip.tracking
    tracking.settings.use_tripod_solver = settings.tripod
    tracking.settings.use_keyframe_selection = settings.auto_keyframes and not settings.tripod
    tracking.settings.refine_intrinsics_focal_length = settings.refine_focal and not settings.tripod
    tracking.settings.refine_intrinsics_principal_point = False
    tracking.settings.refine_intrinsics_radial_distortion = False
    tracking.settings.refine_intrinsics_tangential_distortion = False
    obj = tracking.objects.active
    first, last = _clip_frames(clip)
    a = min(max(settings.keyframe_a, first), last)
    obj.keyframe_a, obj.keyframe_b = a, min(max(settings.keyframe_b, a + 1), last)
    cam = tracking.camera
    cam.units = 'MILLIMETERS'
    cam.sensor_width = settings.sensor_width
    cam.focal_length = settings.focal_length


def _solve_once(clip):
    # Blender writes the principal point back after a solve even when it was not refined, and
    # with non-square pixels it comes back moved (rounding of the aspect-scaled image height);
    # the reconstruction was made with the old one, so keep that.
    principal = tuple(clip.tracking.camera.principal_point)
    _run(bpy.ops.clip.solve_camera)
    clip.tracking.camera.principal_point = principal
    recon = clip.tracking.reconstruction
    if not recon.is_valid:
        raise InputError("the camera solve failed: no frame could be reconstructed")
    return recon.average_error


def solve_tracks(context, clip, settings, target_error=0.3, report=print, masks=None):
    """Solve the clip's tracks; clean and re-solve in steps while the error is above target.
    Markers on the subject (`masks`, {frame: bool mask}, from `subject_masks`) are muted first.

    Returns the final average reprojection error in pixels. Raises InputError if there are too
    few tracks or the solver fails.
    """
    muted = mute_subject_markers(clip, masks or {}, settings.subject_margin)
    if muted:
        report('INFO', f"left out {muted} markers on the segmented subject")
    _run(bpy.ops.clip.clean_tracks, frames=settings.min_track_length, error=0.0, action='DELETE_SEGMENTS')
    usable = _usable_tracks(clip, settings.min_track_length)
    if len(usable) < MIN_SOLVE_TRACKS:
        raise InputError(f"too few tracks to solve: {len(usable)} of at least {settings.min_track_length} "
                         f"frames, the solver needs {MIN_SOLVE_TRACKS}")
    _configure_solver(clip, settings)
    error = _solve_once(clip)
    report('INFO', f"solve: {len(clip.tracking.tracks)} tracks, error {error:.3f} px")
    for step in CLEAN_STEPS:
        if error <= target_error:
            break
        if step < target_error:
            step = target_error
        _run(bpy.ops.clip.clean_tracks, frames=settings.min_track_length, error=step, action='DELETE_TRACK')
        if len(clip.tracking.tracks) < MIN_SOLVE_TRACKS:
            raise InputError(f"cleaning tracks above {step} px left {len(clip.tracking.tracks)} tracks; "
                             f"the footage does not track well enough to solve")
        error = _solve_once(clip)
        report('INFO', f"clean {step} px: {len(clip.tracking.tracks)} tracks, error {error:.3f} px")
    if error > target_error:
        report('WARNING', f"solve error {error:.3f} px is above the target {target_error} px")
    return error


def solve_clip(context, clip, settings, *, target_error=0.3, report=print):
    """Detect, track, clean and solve `clip` with Blender's tracker. Returns the solve error (px)."""
    scene = context.scene
    masks = subject_masks(clip)  # before the copy: the cache folder is named after the clip
    with clip_transaction(context, clip) as work, clip_editor(context, work) as space:
        scene.frame_start, scene.frame_end = _clip_frames(work)
        detect_and_track(context, work, settings, space)
        return solve_tracks(context, work, settings, target_error, report, masks)


def import_tracks(context, clip, filepath, settings, *, replace=True, target_error=0.3, report=print):
    """Tracks from a CSV/JSON file (core.tracks) become the clip's tracks, then solve.
    Returns (number of tracks imported, solve error in px)."""
    tracks = read_tracks(filepath)
    if not tracks:
        raise InputError(f"{filepath}: the file holds no tracks")
    length = clip.frame_duration
    for track in tracks:
        outside = track.frames[(track.frames < 1) | (track.frames > length)]
        if len(outside):
            raise InputError(f"{filepath}: track {track.name!r} has a marker on frame {outside[0]}, "
                             f"outside the clip's frames 1-{length}")
    scene = context.scene
    masks = subject_masks(clip)
    with clip_transaction(context, clip) as work, clip_editor(context, work) as space:
        scene.frame_start, scene.frame_end = _clip_frames(work)
        if replace and len(work.tracking.tracks):
            for track in work.tracking.tracks:
                track.select = True
            _run(bpy.ops.clip.delete_track, confirm=False)
        width, height = work.size
        for track in tracks:
            _write_track(work, track, width, height)
        _goto(scene, space, scene.frame_start)
        return len(tracks), solve_tracks(context, work, settings, target_error, report, masks)


def _write_track(clip, track, width, height):
    """One core Track as a Blender track; a muted marker closes every run so gaps stay gaps."""
    frames = [int(f) for f in track.frames]
    new = clip.tracking.tracks.new(name=track.name, frame=frames[0])
    for frame, co in zip(frames, clip_from_pixels(track.pixels, width, height)):
        new.markers.insert_frame(frame, co=(float(co[0]), float(co[1])))
    present = set(frames)
    for frame in frames:
        if frame + 1 not in present:
            new.markers.insert_frame(frame + 1).mute = True


# --- Scene set-up -------------------------------------------------------------------------------

def _scene_camera(scene):
    camera = scene.camera
    if camera is None or camera.type != 'CAMERA':
        camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
        scene.collection.objects.link(camera)
        scene.camera = camera
    return camera


def _show_clip(scene, camera, clip):
    """The clip as the camera's background, the render size and frame range the clip's."""
    cam = camera.data
    cam.show_background_images = True
    bg = next((b for b in cam.background_images if b.source == 'MOVIE_CLIP'), None)
    if bg is None:
        bg = cam.background_images.new()
        bg.source = 'MOVIE_CLIP'
    bg.clip = clip
    bg.use_camera_clip = False
    scene.render.resolution_x, scene.render.resolution_y = clip.size
    scene.render.resolution_percentage = 100
    aspect = clip.tracking.camera.pixel_aspect  # render aspects are >= 1: only their ratio counts
    scene.render.pixel_aspect_x, scene.render.pixel_aspect_y = max(aspect, 1.0), max(1.0 / aspect, 1.0)
    scene.frame_start, scene.frame_end = _clip_frames(clip)
    scene.active_clip = clip


def _subject_plane(scene, settings, near):
    """The scene's Subject Plane empty, created at `near` with ground = world X-Y if missing."""
    plane = settings.subject_plane
    if plane is None or plane.name not in scene.objects:
        plane = bpy.data.objects.new(SUBJECT_PLANE_NAME, None)
        plane.empty_display_type = 'ARROWS'
        plane.location = near
        plane.rotation_euler = (math.pi / 2, 0.0, 0.0)  # x = world X, y (up) = world Z
        scene.collection.objects.link(plane)
        settings.subject_plane = plane
    return plane


def setup_scene(context, clip, *, follow_solve=True):
    """The scene camera follows the clip's solve (Camera Solver constraint, lens from the tracking
    camera), shows the clip, and the scene gets a Subject Plane. With follow_solve False the
    camera keeps whatever drives it (a fixed or keyed camera). Returns the camera object."""
    scene = context.scene
    recon = clip.tracking.reconstruction
    if follow_solve and not recon.is_valid:
        raise InputError(f"clip {clip.name!r} has no camera solve: run Solve Camera or Import Tracks, "
                         "or Set Fixed Camera")
    camera = _scene_camera(scene)
    _show_clip(scene, camera, clip)
    if follow_solve:
        for con in [c for c in camera.constraints if c.type == 'CAMERA_SOLVER']:
            camera.constraints.remove(con)
        if camera.animation_data is not None:
            camera.animation_data.action = None
        camera.parent = None
        camera.matrix_world = Matrix.Identity(4)
        con = camera.constraints.new('CAMERA_SOLVER')
        con.use_active_clip = False
        con.clip = clip
        lens, shift_x, shift_y = blender_lens_and_shift(clip_intrinsics(clip),
                                                        sensor_width=clip.tracking.camera.sensor_width)
        cam = camera.data
        cam.sensor_fit = 'HORIZONTAL'
        cam.sensor_width = clip.tracking.camera.sensor_width
        cam.lens, cam.shift_x, cam.shift_y = lens, shift_x, shift_y
    bundles = np.array([t.bundle for t in clip.tracking.tracks if t.has_bundle]).reshape(-1, 3)
    near = tuple(np.median(bundles, axis=0)) if len(bundles) else (0.0, 0.0, 0.0)
    _subject_plane(scene, scene.contour_mocap_camera, near)
    return camera


def set_fixed_camera(context, *, focal_length, sensor_width, location, rotation):
    """A camera with a chosen focal length (mm) and pose, no solve: constraints and keys removed."""
    scene = context.scene
    camera = _scene_camera(scene)
    for con in [c for c in camera.constraints if c.type == 'CAMERA_SOLVER']:
        camera.constraints.remove(con)
    if camera.animation_data is not None:
        camera.animation_data.action = None
    cam = camera.data
    if cam.animation_data is not None:
        cam.animation_data.action = None
    cam.type = 'PERSP'
    cam.sensor_fit = 'HORIZONTAL'
    cam.lens, cam.sensor_width = focal_length, sensor_width
    cam.shift_x = cam.shift_y = 0.0
    camera.parent = None
    camera.rotation_mode = 'XYZ'
    camera.location, camera.rotation_euler = location, rotation
    camera.scale = (1.0, 1.0, 1.0)
    if scene.active_clip is not None:
        _show_clip(scene, camera, scene.active_clip)
    return camera


def ground_from_tracks(context, clip, tracks):
    """Move the Subject Plane so that its x-z plane (the ground) passes through three solved tracks."""
    scene = context.scene
    plane = scene.contour_mocap_camera.subject_plane
    if plane is None:
        raise InputError("there is no Subject Plane: run Set Up Capture Scene first")
    if len(tracks) != 3:
        raise InputError(f"select exactly three tracks on the ground, {len(tracks)} selected")
    if not all(t.has_bundle for t in tracks):
        raise InputError("the selected tracks have no 3D position: solve the camera first")
    camera = scene.camera
    solve_to_world = np.eye(4)
    if camera is not None:  # bundles live in the solve's frame, which the camera's own transform moves
        solve_to_world = np.array(camera.matrix_parent_inverse, dtype=float) @ np.array(camera.matrix_basis)
        if camera.parent is not None:
            solve_to_world = np.array(camera.parent.matrix_world, dtype=float) @ solve_to_world
    local = np.array([t.bundle for t in tracks], dtype=float)
    points = local @ solve_to_world[:3, :3].T + solve_to_world[:3, 3]
    toward = np.array(camera.matrix_world.translation) if camera is not None else points.mean(axis=0) + (0, 0, 1)
    current = SubjectFrame.from_matrix(np.array(plane.matrix_world, dtype=float))
    frame = ground_from_points(points, toward, current.axes[:, 0])
    scale = np.array(plane.matrix_world.to_scale())
    matrix = frame.matrix
    matrix[:3, :3] *= scale
    plane.matrix_world = Matrix(matrix.tolist())
    return frame


# --- Operators ----------------------------------------------------------------------------------

def _report_into(operator):
    return lambda level, message: operator.report({level}, message)


class CONTOUR_MOCAP_OT_solve_camera(bpy.types.Operator):
    """Detect, track and solve the active clip's camera with Blender's tracker"""

    bl_idname = "contour_mocap.solve_camera"
    bl_label = "Solve Camera"
    bl_options = {'REGISTER', 'UNDO'}

    target_error: FloatProperty(name="Target Error", default=0.3, min=0.01, subtype='PIXEL',
                                description="Clean bad tracks and re-solve until the error is below this")

    @classmethod
    def poll(cls, context):
        return polls.active_clip(cls, context)

    def execute(self, context):
        scene = context.scene
        try:
            error = solve_clip(context, scene.active_clip, scene.contour_mocap_camera,
                               target_error=self.target_error, report=_report_into(self))
        except ContourMocapError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        self.report({'INFO'}, f"Camera solved: average error {error:.3f} px")
        return {'FINISHED'}


class CONTOUR_MOCAP_OT_import_tracks(bpy.types.Operator):
    """Import 2D tracks (CSV or JSON, pixels from the top-left) into the active clip and solve"""

    bl_idname = "contour_mocap.import_tracks"
    bl_label = "Import Tracks"
    bl_options = {'REGISTER', 'UNDO'}

    filepath: StringProperty(subtype='FILE_PATH')
    filter_glob: StringProperty(default="*.csv;*.json", options={'HIDDEN'})
    replace: BoolProperty(name="Replace Existing Tracks", default=True)
    target_error: FloatProperty(name="Target Error", default=0.3, min=0.01, subtype='PIXEL')

    @classmethod
    def poll(cls, context):
        return polls.active_clip(cls, context)

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}

    def execute(self, context):
        scene = context.scene
        try:
            count, error = import_tracks(context, scene.active_clip, bpy.path.abspath(self.filepath),
                                         scene.contour_mocap_camera, replace=self.replace,
                                         target_error=self.target_error, report=_report_into(self))
        except ContourMocapError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        self.report({'INFO'}, f"Imported {count} tracks; camera solved, average error {error:.3f} px")
        return {'FINISHED'}


class CONTOUR_MOCAP_OT_set_fixed_camera(bpy.types.Operator):
    """Use a camera that does not move: a chosen focal length and pose, no solve"""

    bl_idname = "contour_mocap.set_fixed_camera"
    bl_label = "Set Fixed Camera"
    bl_options = {'REGISTER', 'UNDO'}

    focal_length: FloatProperty(name="Focal Length", default=35.0, min=1.0, soft_max=300.0, unit='CAMERA')
    sensor_width: FloatProperty(name="Sensor Width", default=36.0, min=1.0, soft_max=100.0, unit='CAMERA')
    location: FloatVectorProperty(name="Location", size=3, subtype='TRANSLATION', default=(0.0, -8.0, 1.5))
    rotation: FloatVectorProperty(name="Rotation", size=3, subtype='EULER', default=(math.pi / 2, 0.0, 0.0))

    @classmethod
    def poll(cls, context):
        return context.scene is not None

    def invoke(self, context, event):
        camera = context.scene.camera
        if camera is not None and camera.type == 'CAMERA':
            self.focal_length, self.sensor_width = camera.data.lens, camera.data.sensor_width
            self.location = camera.matrix_world.translation
            self.rotation = camera.matrix_world.to_euler('XYZ')
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        set_fixed_camera(context, focal_length=self.focal_length, sensor_width=self.sensor_width,
                         location=tuple(self.location), rotation=tuple(self.rotation))
        self.report({'INFO'}, f"Fixed camera, {self.focal_length:.1f} mm")
        return {'FINISHED'}


class CONTOUR_MOCAP_OT_setup_scene(bpy.types.Operator):
    """Scene camera follows the solve, the clip is its background, and a Subject Plane to align"""

    bl_idname = "contour_mocap.setup_scene"
    bl_label = "Set Up Capture Scene"
    bl_options = {'REGISTER', 'UNDO'}

    follow_solve: BoolProperty(name="Follow Solve", default=True,
                               description="Drive the camera by the clip's solve; off keeps a fixed or keyed camera")

    @classmethod
    def poll(cls, context):
        return polls.active_clip(cls, context)

    def execute(self, context):
        try:
            setup_scene(context, context.scene.active_clip, follow_solve=self.follow_solve)
        except ContourMocapError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        self.report({'INFO'}, "Capture scene set up: align the Subject Plane with the ground and the path")
        return {'FINISHED'}


class CONTOUR_MOCAP_OT_set_ground_from_tracks(bpy.types.Operator):
    """Put the Subject Plane's ground (its x-z plane) through three selected solved tracks"""

    bl_idname = "contour_mocap.set_ground_from_tracks"
    bl_label = "Set Ground from Tracks"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return polls.active_clip(cls, context)

    def execute(self, context):
        clip = context.scene.active_clip
        selected = [t for t in clip.tracking.tracks if t.select]
        try:
            ground_from_tracks(context, clip, selected)
        except ContourMocapError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        return {'FINISHED'}


classes = (
    CONTOUR_MOCAP_PG_camera,
    CONTOUR_MOCAP_OT_solve_camera,
    CONTOUR_MOCAP_OT_import_tracks,
    CONTOUR_MOCAP_OT_set_fixed_camera,
    CONTOUR_MOCAP_OT_setup_scene,
    CONTOUR_MOCAP_OT_set_ground_from_tracks,
)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register():
    _register_classes()
    bpy.types.Scene.contour_mocap_camera = PointerProperty(type=CONTOUR_MOCAP_PG_camera)


def unregister():
    del bpy.types.Scene.contour_mocap_camera
    _unregister_classes()
