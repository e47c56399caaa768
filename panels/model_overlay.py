"""The model-contour overlay: the reference model's projected outline and bones drawn over the
footage in the Clip Editor, for the current frame and pose, while the artist adjusts the fit.

Cheap by construction: the TrackerModel is cached per armature and rebuilt only when the rig
changes (rest bones, placement, skin mesh); the outline is recomputed only when the pose, the
camera or the frame changed since the last draw (depsgraph and frame-change handlers only mark it
stale). The camera is read from the evaluated depsgraph, never by changing frames in a draw.
Nothing is registered in background mode (no window, no GPU).
"""

import bpy
import numpy as np
from bpy.app.handlers import persistent

from ..core.errors import ContourMocapError, InputError
from ..core.tracker_model import build_tracker_model
from ..operators import camera_bridge, rig_bridge
from ..operators.capture import reference_armature
from .overlay_geometry import overlay_geometry, to_frame_fractions

_handle = None
_models = {}          # armature name -> (rig signature, TrackerModel)
_mesh_versions = {}   # mesh data name -> edits seen by the depsgraph (weights and shape are not cheap to hash)
_last = {"stale": True, "key": None, "lines": None}


def _rig_signature(armature, skin):
    bones = armature.data.bones
    rest = np.empty(len(bones) * 16, np.float32)
    bones.foreach_get("matrix_local", rest)
    return (armature.name_full, skin.name_full, skin.data.name_full, _mesh_versions.get(skin.data.name_full, 0),
            tuple(bone.name for bone in bones), rest.tobytes(),
            np.array(armature.matrix_world).tobytes(), np.array(skin.matrix_world).tobytes())


def model_for(armature):
    """The armature's TrackerModel, rebuilt only when its rig signature changed."""
    rig = armature.contour_mocap_rig
    if rig.mesh is None:
        raise InputError(f"{armature.name!r} has no skin mesh")
    signature = _rig_signature(armature, rig.mesh)
    cached = _models.get(armature.name_full)
    if cached is None or cached[0] != signature:
        reference = rig_bridge.reference_from_armature(armature)
        model = build_tracker_model(reference.skeleton, reference.vertices, reference.skin, reference.triangles,
                                    armature_matrix=np.array(armature.matrix_world), components=reference.components)
        _models[armature.name_full] = cached = (signature, model)
    return cached[1]


def projection_now(scene, depsgraph):
    """P (3, 4) of the scene camera as evaluated now."""
    return camera_bridge.camera_now(scene, scene.camera, depsgraph).projection


def current_lines(context):
    """(outline segments, bone segments) in 0..1 frame coordinates, or None when nothing to draw."""
    if not _last["stale"] and _last["key"] is not None and _last["key"][0] == context.scene.frame_current:
        return _last["lines"]
    _last["stale"] = False
    scene = context.scene
    try:
        armature = reference_armature(context)
        model = model_for(armature)
        basis = rig_bridge.pose_basis(armature, model.skeleton)
        P = projection_now(scene, context.evaluated_depsgraph_get())
    except ContourMocapError:  # nothing to draw until something changes (no retry per redraw)
        _last.update(key=(scene.frame_current,), lines=None)
        return None
    width, height = camera_bridge.render_size(scene)
    key = (scene.frame_current, id(model), basis.tobytes(), P.tobytes(), width, height)
    if key != _last["key"]:
        shape = (height, width)
        geometry = overlay_geometry(model, basis, P, shape)
        outline = [np.stack([line, np.roll(line, -1, axis=0)], axis=1) for line in geometry.outlines]
        outline = np.concatenate(outline) if outline else np.zeros((0, 2, 2))
        _last.update(key=key, lines=(to_frame_fractions(outline, shape), to_frame_fractions(geometry.bones, shape)))
    return _last["lines"]


def _draw():
    context = bpy.context
    scene = context.scene
    settings = getattr(scene, "contour_mocap_sidebar", None)
    space = context.space_data
    showing_active_clip = space.view == "CLIP" and space.clip is not None and space.clip == scene.active_clip
    if settings is None or not settings.show_model_overlay or not showing_active_clip:
        return  # the overlay is drawn in the frame of the active clip's footage
    lines = current_lines(context)
    if lines is None:
        return
    import gpu
    from gpu_extras.batch import batch_for_shader

    region = context.region
    x0, y0 = region.view2d.view_to_region(0.0, 0.0, clip=False)
    x1, y1 = region.view2d.view_to_region(1.0, 1.0, clip=False)
    segments = [lines[0]] + ([lines[1]] if settings.show_model_bones else [])
    points = np.concatenate(segments).reshape(-1, 2) * (x1 - x0, y1 - y0) + (x0, y0)
    if not len(points):
        return
    shader = gpu.shader.from_builtin("POLYLINE_UNIFORM_COLOR")
    batch = batch_for_shader(shader, "LINES", {"pos": points.astype(np.float32)})
    gpu.state.blend_set("ALPHA")
    shader.uniform_float("viewportSize", (region.width, region.height))
    shader.uniform_float("lineWidth", 1.5)
    shader.uniform_float("color", tuple(settings.model_overlay_color))
    batch.draw(shader)
    gpu.state.blend_set("NONE")


def _redraw_clip_editors():
    for window in bpy.context.window_manager.windows:
        for area in window.screen.areas:
            if area.type == "CLIP_EDITOR":
                area.tag_redraw()


@persistent
def _on_depsgraph_update(scene, depsgraph):
    for update in depsgraph.updates:
        if isinstance(update.id, bpy.types.Mesh) and update.is_updated_geometry:
            name = update.id.original.name_full
            _mesh_versions[name] = _mesh_versions.get(name, 0) + 1
    _last["stale"] = True
    settings = getattr(scene, "contour_mocap_sidebar", None)
    if settings is not None and settings.show_model_overlay:
        _redraw_clip_editors()


@persistent
def _on_frame_change(scene, depsgraph=None):
    _last["stale"] = True


def forget(*_args):
    """Drop every cached model and outline (another file's rig may have the same names)."""
    _models.clear()
    _mesh_versions.clear()
    _last.update(stale=True, key=None, lines=None)


_HANDLERS = ((bpy.app.handlers.depsgraph_update_post, _on_depsgraph_update),
             (bpy.app.handlers.frame_change_post, _on_frame_change),
             (bpy.app.handlers.load_post, persistent(forget)))


def register():
    global _handle
    if bpy.app.background or _handle is not None:
        return
    _handle = bpy.types.SpaceClipEditor.draw_handler_add(_draw, (), "WINDOW", "POST_PIXEL")
    for handlers, handler in _HANDLERS:
        handlers.append(handler)


def unregister():
    global _handle
    if _handle is None:
        return
    bpy.types.SpaceClipEditor.draw_handler_remove(_handle, "WINDOW")
    _handle = None
    for handlers, handler in _HANDLERS:
        if handler in handlers:
            handlers.remove(handler)
    forget()
