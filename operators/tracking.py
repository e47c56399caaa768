"""Fit Initial Pose, Track Forward and Propagate Correction: the artist's tracking workflow.

Track and Propagate run as modal operators in the UI (a progress bar, status text, Esc stops and
keeps the finished frames) and synchronously in background mode; both paths drive the same
core.track_run.TrackRun. Keys are written once a run ends or stops, in bulk, only on frames that
carry no key of the artist's (operators/tracked_keys.py), and the operator finishes as one undo
step, so Undo restores the previous action.
"""

import time

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty
from mathutils import Matrix

from ..core.errors import ContourMocapError, InputError
from ..core.fit import FitSettings, Pin, fit_initial_pose
from ..core.silhouette_tracker import SilhouetteTrackerSettings
from ..core.track_run import SOLVERS, TrackRun, neighbouring_range
from . import capture as capture_module
from . import polls, rig_bridge, tracked_keys

_TICK_SECONDS = 0.1
_SOLVER_ITEMS = [(name, name.title(), (module.__doc__ or name).strip().splitlines()[0]) for name, module in SOLVERS.items()]


def _solver_property():
    return EnumProperty(name="Tracker", items=_SOLVER_ITEMS, default=_SOLVER_ITEMS[0][0],
                        description="Which tracker follows the subject from frame to frame")


class _TrackerOptions:
    """The silhouette tracker's out-of-plane freedoms and joint pins as options of the tracking
    operators (so the buttons and the headless commands share them)."""

    turns: BoolProperty(name="Turns", default=True,
                        description="Let the whole body turn about the vertical (an animal turning towards or away "
                                    "from the camera); silhouette tracker only")
    depth: BoolProperty(name="Nearer / Farther", default=True,
                        description="Let the body move towards or away from the camera across the Subject Plane "
                                    "(the animal grows or shrinks in the image); silhouette tracker only")
    leg_abduction: BoolProperty(name="Leg Abduction", default=False,
                                description="Let the legs swing sideways out of the motion plane; silhouette tracker only")
    relabel_legs: BoolProperty(name="Relabel Legs", default=True,
                               description="When the run ends, give each leg pair the labelling whose legs move "
                                           "most smoothly over all its frames (mends stretches where left and right "
                                           "were exchanged after the legs crossed); silhouette tracker only")
    use_pins: BoolProperty(name="Use Joint Pins", default=True,
                           description="On every tracked frame, pull joints towards the markers of clip tracks named "
                                       "after bones ('<bone>' or '<bone> tail'), e.g. a paw followed by the clip "
                                       "tracker; silhouette tracker only")

    def _settings(self):
        """The chosen tracker's settings with these options (None: the tracker's defaults)."""
        if self.solver != "silhouette":
            return None
        return SilhouetteTrackerSettings(root_yaw=self.turns, root_depth=self.depth, leg_abduction=self.leg_abduction,
                                         relabel_iterations=SilhouetteTrackerSettings.relabel_iterations
                                         if self.relabel_legs else 0)

    def _pins_of(self, capture):
        """frame -> the joint pins on it, or None when pins are off."""
        if not self.use_pins:
            return None
        clip, skeleton = capture.clip, capture.model.skeleton
        return lambda frame: pins_from_tracks(clip, frame, skeleton)

    def _run(self, context, capture, start, frames):
        """A TrackRun from the pose on `start` over `frames` with this operator's tracker options."""
        basis = current_basis(context, capture.armature, capture.model.skeleton, start)
        return TrackRun(capture.model, start, basis, frames, capture.mask, capture.projection, capture.subject_frame,
                        self.solver, self._settings(), pins_of=self._pins_of(capture))


def _clip_frames(clip):
    first = clip.frame_start
    return first, first + clip.frame_duration - 1


def _has_reference(context):
    return any(o.type == "ARMATURE" and o.contour_mocap_rig.is_reference for o in context.scene.objects)


def _poll_inputs(cls, context):
    if not polls.active_clip(cls, context):
        return False
    if not _has_reference(context):
        cls.poll_message_set("Make a reference model first (Make Reference Model or Add Default Dog)")
        return False
    return True


def current_basis(context, armature, skeleton, frame):
    scene = context.scene
    if scene.frame_current != frame:
        scene.frame_set(frame)
    return rig_bridge.pose_basis(armature, skeleton)


def set_pose(armature, skeleton, basis):
    for j, name in enumerate(skeleton.names):
        armature.pose.bones[name].matrix_basis = Matrix(basis[j].tolist())


def pins_from_tracks(clip, frame, skeleton):
    """Joint pins from the clip's tracks named after bones: `<bone>` pins the bone's head,
    `<bone> tail` its tail, at the track's marker on this frame."""
    width, height = clip.size
    pins = []
    for track in clip.tracking.tracks:
        name, end = (track.name[:-5], "tail") if track.name.endswith(" tail") else (track.name, "head")
        if name not in skeleton.names:
            continue
        marker = track.markers.find_frame(frame - clip.frame_start + 1)
        if marker is None or marker.mute:
            continue
        pins.append(Pin(skeleton.names.index(name), end, marker.co[0] * width, (1.0 - marker.co[1]) * height))
    return pins


class CONTOUR_MOCAP_OT_fit_initial_pose(bpy.types.Operator):
    bl_description = ("Place, scale and pose the reference model on this frame so its silhouette lies slightly inside "
                      "the subject's mask; clip tracks named after bones pin those joints")
    bl_idname = "contour_mocap.fit_initial_pose"
    bl_label = "Fit Initial Pose"
    bl_options = {"REGISTER", "UNDO"}

    fit_bone_scales: BoolProperty(name="Fit Bone Scales", default=True,
                                  description="Scale bones (symmetric pairs together) as well as posing them")
    use_pins: BoolProperty(name="Use Joint Pins", default=True,
                           description="Pull joints towards clip tracks named after bones ('<bone>' or '<bone> tail')")
    inside_margin: FloatProperty(name="Inside Margin", default=2.0, min=0.0, soft_max=10.0, subtype="PIXEL",
                                 description="How far inside the subject's outline the model's silhouette should stay")

    @classmethod
    def poll(cls, context):
        return _poll_inputs(cls, context)

    def execute(self, context):
        scene = context.scene
        frame = scene.frame_current
        wm = context.window_manager
        try:
            capture = capture_module.gather(context)
            skeleton = capture.model.skeleton
            mask = capture.mask(frame)
            P = capture.projection(frame)
            start = current_basis(context, capture.armature, skeleton, frame)
            pins = pins_from_tracks(capture.clip, frame, skeleton) if self.use_pins else []
            settings = FitSettings(inside_margin=self.inside_margin, fit_bone_scales=self.fit_bone_scales)
            wm.progress_begin(0, settings.progress_steps)
            try:
                result = fit_initial_pose(capture.model, mask, P, capture.subject_frame, start_basis=start,
                                          pins=pins, settings=settings, progress=lambda i, n: wm.progress_update(i))
            finally:
                wm.progress_end()
        except ContourMocapError as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        set_pose(capture.armature, skeleton, result.basis)
        tracked_keys.key_pose(capture.armature, skeleton, frame, result.basis)
        message = f"Fitted on frame {frame}: silhouette IoU {result.iou:.2f}, {100 * result.outside_fraction:.0f}% outside the mask"
        if pins:
            message += f", {len(pins)} pins within {result.pin_errors.max():.1f} px"
        self.report({"INFO"}, message)
        return {"FINISHED"}


FLAG_MARKER = "Contour Mocap: check"
LAST_RUN = "contour_mocap_last_run"


def _mark_flagged(scene, tracked, flagged):
    """Timeline markers on the frames whose fit is poor, replacing old ones on re-tracked frames."""
    tracked, flagged = set(tracked), set(flagged)
    for marker in list(scene.timeline_markers):
        if marker.name == FLAG_MARKER and marker.frame in tracked:
            scene.timeline_markers.remove(marker)
    for frame in sorted(flagged):
        scene.timeline_markers.new(FLAG_MARKER, frame=frame)


def flagged_frames(scene):
    return sorted(m.frame for m in scene.timeline_markers if m.name == FLAG_MARKER)


class _TrackingOperator:
    """Shared modal/background driver of one or more TrackRuns, keys written when it ends."""


    @classmethod
    def poll(cls, context):
        return _poll_inputs(cls, context)

    def _prepare(self, context):
        self._started = time.perf_counter()
        capture = capture_module.gather(context)
        runs = self._make_runs(context, capture)
        if not any(len(run) for run in runs):
            raise InputError("there are no frames to track from here (the next frame is the artist's or the clip ends)")
        capture.prefetch([run.start_frame for run in runs] + [f for run in runs for f in run.frames])
        self._capture, self._runs_left, self._finished_runs = capture, list(runs), []
        self._total = sum(len(run) for run in runs)
        self._start_frame = context.scene.frame_current

    def _step(self):
        run = self._runs_left[0]
        run.step()
        if run.finished:
            self._finished_runs.append(self._runs_left.pop(0))

    def _done_count(self):
        return sum(len(run.done) for run in self._finished_runs + self._runs_left[:1])

    def _finish(self, context, stopped=False, error=None):
        runs = self._finished_runs + self._runs_left[:1]
        relabelled, relabel_error = [], None
        try:
            relabelled = [f for run in runs for f in run.relabel()]
        except Exception as failure:  # the tracked poses stand as they are
            relabel_error = failure
        for run in self._finished_runs + self._runs_left:     # their second processes end here
            run.close()
        done = [t for run in runs for t in run.done]
        capture = self._capture
        if done:
            skeleton = capture.model.skeleton
            frames = [t.frame for t in done]
            basis = np.stack([t.basis for t in done])
            starts = np.stack([run.start_basis for run in runs for _ in run.done])
            moving = np.abs(basis - starts).max(axis=(0, 2, 3)) > 1e-12
            order = np.argsort(frames)
            tracked_keys.write_tracked(capture.armature, skeleton, np.asarray(frames)[order], basis[order],
                                       np.array([t.fit_score for t in done])[order], moving)
            # how the run's time splits between the tracker itself and everything around it
            context.scene[LAST_RUN] = {"frames": len(done), "seconds": time.perf_counter() - self._started,
                                       "tracker_seconds": sum(run.core_seconds for run in runs),
                                       "relabelled": sorted(relabelled)}
        context.scene.frame_set(self._start_frame)
        flagged = sorted(f for run in runs for f in run.flagged())
        message = f"Tracked {len(done)} of {self._total} frames"
        if stopped:
            message += " (stopped)"
        if relabelled:
            message += f"; legs relabelled on {len(relabelled)} frames"
        if relabel_error is not None:
            message += f"; leg labels kept as tracked ({type(relabel_error).__name__}: {relabel_error})"
        if flagged:
            message += f"; poor fit on frames {', '.join(map(str, flagged[:12]))}{' ...' if len(flagged) > 12 else ''}"
        _mark_flagged(context.scene, [t.frame for t in done], flagged)
        if error is not None:
            kind = "" if isinstance(error, ContourMocapError) else f"{type(error).__name__}: "
            self.report({"ERROR"}, f"{message}; stopped at an error: {kind}{error}")
        else:
            self.report({"WARNING"} if flagged else {"INFO"}, message)
        return {"FINISHED"} if done else {"CANCELLED"}

    def execute(self, context):
        try:
            self._prepare(context)
        except ContourMocapError as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        wm = context.window_manager
        wm.progress_begin(0, self._total)
        try:
            while self._runs_left:
                self._step()
                wm.progress_update(self._done_count())
        except Exception as error:  # any failure keeps the frames finished before it
            return self._finish(context, error=error)
        finally:
            wm.progress_end()
        return self._finish(context)

    def invoke(self, context, event):
        if bpy.app.background:
            return self.execute(context)
        try:
            self._prepare(context)
        except ContourMocapError as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.01, window=context.window)
        wm.progress_begin(0, self._total)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type == "ESC":
            return self._end_modal(context, stopped=True)
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        deadline = time.perf_counter() + _TICK_SECONDS
        try:
            while self._runs_left and time.perf_counter() < deadline:
                self._step()
        except Exception as error:
            return self._end_modal(context, error=error)
        done = self._done_count()
        context.window_manager.progress_update(done)
        context.workspace.status_text_set(f"Contour Mocap: tracked {done} of {self._total} frames (Esc to stop)")
        if not self._runs_left:
            return self._end_modal(context)
        return {"RUNNING_MODAL"}

    def _end_modal(self, context, stopped=False, error=None):
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        context.workspace.status_text_set(None)
        return self._finish(context, stopped=stopped, error=error)


class CONTOUR_MOCAP_OT_track_forward(_TrackerOptions, _TrackingOperator, bpy.types.Operator):
    bl_description = ("Track the reference model forward from this frame, keying every tracked frame; "
                      "stops before the next frame the artist keyed")
    bl_idname = "contour_mocap.track_forward"
    bl_label = "Track Forward"
    bl_options = {"REGISTER", "UNDO"}

    frame_count: IntProperty(name="Frames", default=0, min=0,
                             description="How many frames to track (0: to the end of the clip)")
    solver: _solver_property()

    def _make_runs(self, context, capture):
        start = context.scene.frame_current
        first, last = _clip_frames(capture.clip)
        if not first <= start <= last:
            raise InputError(f"frame {start} is outside clip {capture.clip.name!r} ({first}..{last})")
        end = last if self.frame_count == 0 else min(last, start + self.frame_count)
        artist = sorted(f for f in tracked_keys.artist_frames(capture.armature) if f > start)
        if artist:
            end = min(end, artist[0] - 1)
        return [self._run(context, capture, start, range(start + 1, end + 1))]


class CONTOUR_MOCAP_OT_propagate_correction(_TrackerOptions, _TrackingOperator, bpy.types.Operator):
    bl_description = ("Re-track forward and backward from the pose the artist corrected and keyed on this frame, up to "
                      "the neighbouring corrected frames; keys the artist set are never changed")
    bl_idname = "contour_mocap.propagate_correction"
    bl_label = "Propagate Correction"
    bl_options = {"REGISTER", "UNDO"}

    frame_count: IntProperty(name="Frames", default=0, min=0,
                             description="At most this many frames each way (0: up to the neighbouring corrections)")
    solver: _solver_property()

    def _make_runs(self, context, capture):
        frame = context.scene.frame_current
        artist = tracked_keys.artist_frames(capture.armature)
        if frame not in artist:
            raise InputError(f"frame {frame} holds no pose keyed by the artist: correct the pose and key it first")
        first, last = _clip_frames(capture.clip)
        forward, backward = neighbouring_range(frame, artist, first, last, self.frame_count or None)
        return [self._run(context, capture, frame, frames) for frames in (forward, backward) if frames]


class CONTOUR_MOCAP_OT_smooth_keys(bpy.types.Operator):
    bl_idname = "contour_mocap.smooth_keys"
    bl_label = "Smooth Tracked Keys"
    bl_description = ("Smooth the tracked keys over time with a zero-lag Gaussian; keys the artist set "
                      "stay exactly as they are and the curve passes through them")
    bl_options = {"REGISTER", "UNDO"}

    sigma: FloatProperty(name="Smoothing", default=1.5, min=0.1, soft_max=6.0,
                         description="Width of the Gaussian, in frames")

    @classmethod
    def poll(cls, context):
        return _poll_inputs(cls, context)

    def execute(self, context):
        from ..core.key_smoothing import smooth_poses

        try:
            armature = capture_module.reference_armature(context)
            skeleton = rig_bridge.reference_from_armature(armature).skeleton
        except ContourMocapError as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        keyed = sorted(tracked_keys.keyed_frames(armature))
        artist = tracked_keys.artist_frames(armature)
        tracked = [f for f in keyed if f not in artist]
        if len(tracked) < 3:
            self.report({"ERROR"}, "There are fewer than three tracked frames to smooth: run Track Forward first")
            return {"CANCELLED"}
        frames = list(range(keyed[0], keyed[-1] + 1))
        current = context.scene.frame_current
        basis = np.stack([current_basis(context, armature, skeleton, f) for f in frames])
        context.scene.frame_set(current)
        fixed = np.array([f not in tracked for f in frames])
        smoothed = smooth_poses(basis, fixed, self.sigma)
        rows = [k for k, f in enumerate(frames) if f in tracked]
        moving = np.abs(smoothed[rows] - basis[rows]).max(axis=(0, 2, 3)) > 1e-12
        scores = np.array(tracked_keys.fit_scores(armature, [frames[k] for k in rows]))
        tracked_keys.write_tracked(armature, skeleton, [frames[k] for k in rows], smoothed[rows], scores, moving)
        self.report({"INFO"}, f"Smoothed {len(rows)} tracked frames; {len(artist)} artist frames kept")
        return {"FINISHED"}


def menu_dopesheet_key(self, context):
    self.layout.separator()
    self.layout.operator(CONTOUR_MOCAP_OT_propagate_correction.bl_idname)
    self.layout.operator(CONTOUR_MOCAP_OT_smooth_keys.bl_idname)


classes = (CONTOUR_MOCAP_OT_fit_initial_pose, CONTOUR_MOCAP_OT_track_forward, CONTOUR_MOCAP_OT_propagate_correction,
           CONTOUR_MOCAP_OT_smooth_keys)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register():
    _register_classes()
    bpy.types.DOPESHEET_MT_key.append(menu_dopesheet_key)


def unregister():
    bpy.types.DOPESHEET_MT_key.remove(menu_dopesheet_key)
    _unregister_classes()
