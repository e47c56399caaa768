"""Segment Subject: cut the animal out of the active clip, frame by frame (core.segment).

Settings live on the clip (clip.contour_mocap_segment). The first frame starts from a Blender
Mask datablock, a box, or annotation strokes (layer "Keep", optional "Remove"); a correction
re-cuts the current frame from its cached mask with those strokes and re-propagates up to the
next corrected frame; a full run keeps the corrections inside its range as key frames. Masks go to a PNG cache beside the .blend (`cache_dir`, relative); a run
stages its files and commits them when it ends, so a run that cannot start overwrites nothing,
and Esc or an error part-way keeps the finished frames (each whole) and writes no later one. The modal path runs a few frames per timer tick with a progress bar; in
background mode the same loop runs synchronously.
"""

import time
from pathlib import Path

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, FloatVectorProperty, IntProperty, PointerProperty, StringProperty

from ..core.errors import ContourMocapError, InputError
from ..core.segment import SegmentSettings, check_key_mask
from ..core.segment_cache import MaskCache
from ..core.segment_init import correct_mask, mask_from_box, mask_from_strokes, rasterize_strokes
from ..core.segment_run import SegmentRun
from . import polls, segment_overlay
from .segment_bridge import annotation_strokes, box_pixels, clip_index, clip_source, rasterize_mask

_TICK_SECONDS = 0.1  # segmentation time per modal timer tick; the UI stays responsive


class CONTOUR_MOCAP_PG_segment(bpy.types.PropertyGroup):
    """Segmentation settings of a movie clip (clip.contour_mocap_segment)."""

    cache_dir: StringProperty(name="Mask Cache", subtype='DIR_PATH', default="",
                              options={'PATH_SUPPORTS_BLEND_RELATIVE'},
                              description="Folder of the mask PNGs, relative to the .blend "
                                          "(empty: //<blend name>_masks/<clip name>/)")
    init_source: EnumProperty(name="Start From", default='MASK',
                              description="What outlines the subject on the start frame", items=(
        ('MASK', "Mask", "A Blender Mask datablock drawn on the start frame"),
        ('BOX', "Box", "A box around the subject"),
        ('STROKES', "Strokes", "Annotation strokes on the subject (Keep layer) and off it (Remove layer)"),
    ))
    mask: PointerProperty(name="Mask", type=bpy.types.Mask, description="Mask of the subject on the start frame")
    box_min: FloatVectorProperty(name="Box Min", size=2, default=(0.25, 0.25), min=0.0, max=1.0,
                                 description="Lower-left corner of the box, 0..1 of the frame")
    box_max: FloatVectorProperty(name="Box Max", size=2, default=(0.75, 0.75), min=0.0, max=1.0,
                                 description="Upper-right corner of the box, 0..1 of the frame")
    keep_layer: StringProperty(name="Keep Layer", default="Keep", description="Annotation layer marking the subject")
    remove_layer: StringProperty(name="Remove Layer", default="Remove", description="Annotation layer marking background")
    stroke_width: IntProperty(name="Stroke Width", default=8, min=1, soft_max=64, subtype='PIXEL',
                              description="Width in pixels of the keep/remove annotation strokes when cut into the mask")
    frame_start: IntProperty(name="Start", default=1, description="First frame (the one the start mask is drawn on)")
    frame_end: IntProperty(name="End", default=0, description="Last frame; 0 runs to the end of the clip")
    work_scale: FloatProperty(name="Working Scale", default=SegmentSettings().work_scale, min=0.1, max=1.0,
                              description="Fraction of the frame size GrabCut and the flow run at. Finer "
                                          "keeps more of thin legs on sharp footage but runs slower, and "
                                          "on blurred footage lets in background of the animal's colour")
    refine_scale: FloatProperty(name="Edge Scale", default=SegmentSettings().refine_scale, min=0.0, max=1.0,
                                description="Each frame's edge is cut again at this fraction of the frame size, "
                                            "close to the edge only (thin legs, hooves, gaps between legs); "
                                            "0 (or not above the Working Scale) leaves the Working Scale's "
                                            "edge, about twice as fast on one core")
    refine_band: FloatProperty(name="Edge Band", default=SegmentSettings().refine_band, min=2.0, soft_max=64.0,
                               description="How far (frame pixels) the Edge Scale's cut may move the edge either "
                                           "side: wider brings back lower legs and hooves the Working Scale lost, "
                                           "at more time; narrower keeps out more background of the animal's colour")
    refine_cut: EnumProperty(name="Edge Cut", default=SegmentSettings().refine_cut,
                             items=[("graph", "Graph Cut", "GrabCut: smooth outlines with the gaps between legs "
                                                           "open, what the tracker does best on"),
                                    ("filter", "Filter", "Colours smoothed along the footage's edges: about twice "
                                                         "as fast and closer to the animal's outline, but ragged "
                                                         "edges and closed leg gaps make tracking worse")],
                             description="How the Edge Scale's cut decides the edge")
    seed: IntProperty(name="Seed", default=SegmentSettings().seed, min=0,
                      description="Of the colour models' random sampling: the same seed gives the same masks; "
                                  "another shows how much the masks depend on chance")
    show_overlay: BoolProperty(name="Show Mask", default=True, description="Draw the cached mask over the footage")
    overlay_opacity: FloatProperty(name="Opacity", default=0.4, min=0.0, max=1.0, subtype='FACTOR',
                                   description="How strongly the cached mask tints the footage")
    flagged: StringProperty(name="Flagged Frames", default="",
                            description="Frames of the last run where the subject looked lost")


def segment_settings(settings):
    """The core's SegmentSettings from the clip's segmentation properties."""
    return SegmentSettings(work_scale=settings.work_scale, refine_scale=settings.refine_scale,
                           refine_band=settings.refine_band, refine_cut=settings.refine_cut, seed=settings.seed)


def cache_folder(clip, settings):
    """Absolute mask cache folder; the stored path stays relative to the .blend."""
    if not settings.cache_dir:
        if not bpy.data.filepath:
            raise InputError("save the .blend first: the mask cache is a folder beside it")
        return Path(bpy.path.abspath(f"//{bpy.path.display_name_from_filepath(bpy.data.filepath)}_masks"))\
            / bpy.path.clean_name(clip.name)
    if settings.cache_dir.startswith("//") and not bpy.data.filepath:
        raise InputError("save the .blend first: the mask cache path is relative to it")
    return Path(bpy.path.abspath(settings.cache_dir))


def _relative(path):
    try:
        return bpy.path.relpath(str(path))
    except ValueError:  # another drive on Windows
        return str(path)


def start_key(clip, settings, source, index, frame):
    """The start frame's mask from the Mask datablock, the box or the annotation strokes."""
    image = source.read(index)
    size = (image.shape[1], image.shape[0])
    if tuple(clip.size) != size:
        raise InputError(f"clip {clip.name!r} is {clip.size[0]}x{clip.size[1]} but its frames read as "
                         f"{size[0]}x{size[1]}")
    keep, remove = _strokes(clip, settings, frame, image.shape)
    if settings.init_source == 'MASK':
        if settings.mask is None:
            raise InputError("choose the Mask datablock that outlines the subject on the start frame")
        return check_key_mask(rasterize_mask(settings.mask, size), image.shape, f"the mask {settings.mask.name!r}")
    if settings.init_source == 'BOX':
        return mask_from_box(image, box_pixels(settings.box_min, settings.box_max, size), keep, remove)
    if keep is None:
        raise InputError(f"no strokes on annotation layer {settings.keep_layer!r} at frame {frame}")
    return mask_from_strokes(image, keep, remove)


def _strokes(clip, settings, frame, shape):
    masks = []
    for layer in (settings.keep_layer, settings.remove_layer):
        strokes = annotation_strokes(clip, layer, frame)
        masks.append(rasterize_strokes(shape, strokes, settings.stroke_width) if strokes else None)
    return masks


def prepare_run(context, clip, correct=False):
    """Check everything and build the SegmentRun; raises ContourMocapError, changes nothing."""
    settings = clip.contour_mocap_segment
    source = clip_source(clip)
    cache = MaskCache(cache_folder(clip, settings))
    frame = context.scene.frame_current if correct else settings.frame_start
    start = clip_index(clip, frame)
    if not 0 <= start < len(source):
        raise InputError(f"frame {frame} is outside clip {clip.name!r} (frames {clip.frame_start}.."
                         f"{clip.frame_start + len(source) - 1})")
    end = len(source) - 1 if settings.frame_end <= 0 else clip_index(clip, settings.frame_end)
    if end < start:
        raise InputError(f"the end frame {settings.frame_end} is before the start frame {frame}")
    keys = {}
    names = {name: i for i, name in enumerate(source.names)}
    if correct:
        name = source.names[start]
        if not cache.has(name):
            raise InputError(f"frame {frame} has no mask to correct yet: segment it first")
        image = source.read(start)
        keep, remove = _strokes(clip, settings, frame, image.shape)
        if keep is None and remove is None:
            raise InputError(f"no strokes on the {settings.keep_layer!r} or {settings.remove_layer!r} "
                             f"annotation layers at frame {frame}")
        keys[start] = correct_mask(image, cache.read(name, image.shape), keep, remove)
        later = [names[k] for k in cache.key_names() if k in names and names[k] > start]
        end = min([end] + [i - 1 for i in later])  # the next correction and after stay as they are
        earlier = [(names[k], cache.read(k, image.shape, keys=True))
                   for k in cache.key_names() if k in names and names[k] < start]
    else:
        keys[start] = start_key(clip, settings, source, start, frame)
        earlier = []
        shape = (clip.size[1], clip.size[0])
        for name in cache.key_names():  # corrections later in the range stay the artist's
            if name in names and start < names[name] <= end:
                keys[names[name]] = cache.read(name, shape, keys=True)
    run = SegmentRun(source, cache, keys, start, end, segment_settings(settings),
                     store_keys=True, earlier_keys=earlier, keep_on_error=True)
    return run, settings, cache


def finish_run(run, settings, cache, clip):
    summary = run.finish()
    if not settings.cache_dir:
        settings.cache_dir = _relative(cache.folder) + "/"
    settings.flagged = ", ".join(str(clip.frame_start + i) for i in run.flagged)
    segment_overlay.forget(cache.folder)
    return summary


class CONTOUR_MOCAP_OT_segment(bpy.types.Operator):
    """Cut the subject out of the active clip's frames with GrabCut, propagated frame to frame"""

    bl_idname = "contour_mocap.segment"
    bl_label = "Segment Subject"
    bl_options = {'REGISTER', 'UNDO'}

    correct: BoolProperty(name="Correct Frame", default=False,
                          description="Re-cut the current frame with the annotation strokes and re-propagate "
                                      "up to the next corrected frame")

    _timer = None
    _run = None

    @classmethod
    def poll(cls, context):
        return polls.active_clip(cls, context)

    def _prepare(self, context):
        clip = context.scene.active_clip
        try:
            self._run, self._settings, self._cache = prepare_run(context, clip, self.correct)
        except ContourMocapError as error:
            self.report({'ERROR'}, str(error))
            return False
        self._clip = clip
        return True

    def _finish(self, context, stopped=False):
        summary = finish_run(self._run, self._settings, self._cache, self._clip)
        flagged = f", flagged frames: {self._settings.flagged}" if self._settings.flagged else ""
        stop = " (stopped)" if stopped else ""
        self.report({'WARNING'} if flagged or stopped else {'INFO'},
                    f"segmented {summary['frames']} frames at {summary['fps']:.1f} fps{stop}{flagged}")
        return {'FINISHED'}

    def _step(self, context):
        """One frame; False when done. An error is reported, not raised, and the frames finished
        before it are kept (committed) so a re-run starts from a whole cache."""
        try:
            return self._run.step()
        except Exception as error:
            summary = finish_run(self._run, self._settings, self._cache, self._clip)
            kind = "" if isinstance(error, ContourMocapError) else f"{type(error).__name__}: "
            self.report({'ERROR'}, f"segmentation stopped at an error after {summary['frames']} frames, which "
                                   f"are kept: {kind}{error}")
            raise _Failed() from error

    def execute(self, context):
        if not self._prepare(context):
            return {'CANCELLED'}
        try:
            while self._step(context):
                pass
        except _Failed:
            return {'FINISHED'} if self._run.done else {'CANCELLED'}
        return self._finish(context)

    def invoke(self, context, event):
        if bpy.app.background:
            return self.execute(context)
        if not self._prepare(context):
            return {'CANCELLED'}
        wm = context.window_manager
        wm.progress_begin(0, self._run.progress_total)
        self._timer = wm.event_timer_add(0.01, window=context.window)
        wm.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def modal(self, context, event):
        wm = context.window_manager
        if event.type == 'ESC':
            self._end_modal(context)
            return self._finish(context, stopped=True)
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        deadline = time.perf_counter() + _TICK_SECONDS
        try:
            while time.perf_counter() < deadline:
                if not self._step(context):
                    self._end_modal(context)
                    return self._finish(context)
        except _Failed:
            self._end_modal(context)
            return {'FINISHED'} if self._run.done else {'CANCELLED'}
        wm.progress_update(self._run.progress)
        if self._run.reading_background:
            status = f"Reading the clip's background: {self._run.background_read}/{self._run.background_frames} frames"
        else:
            status = f"Segmenting: {self._run.done}/{self._run.total} frames"
        context.workspace.status_text_set(f"{status} (Esc stops)")
        return {'RUNNING_MODAL'}

    def _end_modal(self, context):
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        context.workspace.status_text_set(None)
        if context.area is not None:
            context.area.tag_redraw()

    def cancel(self, context):
        self._end_modal(context)
        self._run.abort()


class _Failed(Exception):
    """A reported failure inside the run; the frames finished before it are already committed."""


classes = (CONTOUR_MOCAP_PG_segment, CONTOUR_MOCAP_OT_segment)

_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register():
    _register_classes()
    bpy.types.MovieClip.contour_mocap_segment = PointerProperty(type=CONTOUR_MOCAP_PG_segment)
    segment_overlay.register()


def unregister():
    segment_overlay.unregister()
    del bpy.types.MovieClip.contour_mocap_segment
    _unregister_classes()
