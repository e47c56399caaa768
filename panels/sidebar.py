"""The "Mocap" sidebar tab of the Clip Editor and the 3D Viewport, in the artist's workflow order.

Each panel's content is one function of (layout, context) so both editors share it; the classes
are made per editor by `_panels`. Buttons are plain `layout.operator` calls: Blender greys them out
through the operator's poll and shows its poll message in the tooltip, so the panels never
duplicate those checks. Settings are the PropertyGroups' own properties (their descriptions are
the tooltips).
"""

import bpy

from ..core.errors import InputError
from ..operators.capture import reference_armature
from ..operators.tracking import flagged_frames
from ..properties import COMPONENT_ITEMS


def _reference(context):
    """(the reference armature or None, why there is none)."""
    try:
        return reference_armature(context), ""
    except InputError as error:
        message = str(error)
        return None, message[:1].upper() + message[1:]


def _column(layout, heading):
    column = layout.column(align=True)
    column.label(text=heading)
    return column


# --- Footage & Segmentation ------------------------------------------------------------------

def draw_footage(layout, context):
    scene = context.scene
    layout.prop(scene, "active_clip", text="Footage")
    clip = scene.active_clip
    if clip is None:
        layout.label(text="Open the footage in the Clip Editor", icon="INFO")
    else:
        settings = clip.contour_mocap_segment
        layout.prop(settings, "init_source", expand=True)
        if settings.init_source == "MASK":
            layout.prop(settings, "mask")
        elif settings.init_source == "BOX":
            layout.prop(settings, "box_min")
            layout.prop(settings, "box_max")
        else:
            layout.prop(settings, "keep_layer")
            layout.prop(settings, "remove_layer")
        row = layout.row(align=True)
        row.prop(settings, "frame_start")
        row.prop(settings, "frame_end")
    column = layout.column(align=True)
    column.operator("contour_mocap.segment", icon="MOD_MASK")
    column.operator("contour_mocap.segment", text="Correct Frame").correct = True
    if clip is not None and clip.contour_mocap_segment.flagged:
        layout.label(text=f"Check frames {clip.contour_mocap_segment.flagged}", icon="ERROR")


def draw_mask_options(layout, context):
    clip = context.scene.active_clip
    if clip is None:
        layout.label(text="No footage")
        return
    settings = clip.contour_mocap_segment
    layout.prop(settings, "cache_dir")
    layout.prop(settings, "work_scale")
    layout.prop(settings, "refine_scale")
    layout.prop(settings, "refine_band")
    layout.prop(settings, "refine_cut")
    layout.prop(settings, "seed")
    layout.prop(settings, "stroke_width")
    row = layout.row(align=True)
    row.prop(settings, "show_overlay")
    row.prop(settings, "overlay_opacity")


# --- Camera & Scene --------------------------------------------------------------------------

def draw_camera(layout, context):
    scene = context.scene
    clip = scene.active_clip
    if clip is not None and clip.tracking.reconstruction.is_valid:
        layout.label(text=f"Solved: {clip.tracking.reconstruction.average_error:.3f} px", icon="CHECKMARK")
    column = layout.column(align=True)
    column.operator("contour_mocap.solve_camera", icon="CAMERA_DATA")
    column.operator("contour_mocap.import_tracks", icon="IMPORT")
    column.operator("contour_mocap.set_fixed_camera", icon="FIXED_SIZE")
    layout.operator("contour_mocap.setup_scene", icon="SCENE_DATA")
    layout.prop(scene.contour_mocap_camera, "subject_plane")
    layout.operator("contour_mocap.set_ground_from_tracks")


def draw_solve_options(layout, context):
    settings = context.scene.contour_mocap_camera
    layout.prop(settings, "tripod")
    layout.prop(settings, "refine_focal")
    layout.prop(settings, "focal_length")
    layout.prop(settings, "sensor_width")
    layout.prop(settings, "auto_keyframes")
    if not settings.auto_keyframes:
        row = layout.row(align=True)
        row.prop(settings, "keyframe_a")
        row.prop(settings, "keyframe_b")
    for name in ("correlation_min", "feature_spacing", "detect_threshold", "redetect_every", "min_track_length",
                 "subject_margin"):
        layout.prop(settings, name)


# --- Reference Model -------------------------------------------------------------------------

def draw_reference(layout, context):
    row = layout.row(align=True)
    row.operator("contour_mocap.add_default_dog", icon="OUTLINER_OB_ARMATURE")
    row.operator("contour_mocap.make_reference_model")
    armature, problem = _reference(context)
    if armature is None:
        layout.label(text=problem, icon="INFO")
        return
    layout.label(text=armature.name, icon="ARMATURE_DATA")
    layout.prop(armature.contour_mocap_rig, "mesh")
    settings = [bone.contour_mocap for bone in armature.data.bones]
    column = _column(layout, f"{len(settings)} bones, {sum(s.locked for s in settings)} locked, "
                             f"{sum(bool(s.mirror) for s in settings) // 2} symmetric pairs")
    for identifier, name, _ in COMPONENT_ITEMS:
        count = sum(s.component == identifier for s in settings)
        if count:
            column.label(text=f"{name}: {count} bones")


def draw_active_bone(layout, context):
    armature, problem = _reference(context)
    bone = armature.data.bones.active if armature is not None else None
    if bone is None:
        layout.label(text=problem or "Make a bone active to edit its settings")
        return
    layout.label(text=bone.name, icon="BONE_DATA")
    settings = bone.contour_mocap
    layout.prop(settings, "component")
    layout.prop(settings, "locked")
    layout.prop_search(settings, "mirror", armature.data, "bones")


def draw_model_files(layout, context):
    column = _column(layout, "Import")
    column.operator("contour_mocap.import_asf", text="Skeleton (.asf)")
    column.operator("contour_mocap.import_wgt", text="Skin Weights (.wgt)")
    column = _column(layout, "Export")
    column.operator("contour_mocap.export_asf", text="Skeleton (.asf)")
    column.operator("contour_mocap.export_wgt", text="Skin Weights (.wgt)")


# --- Initial Fit, Track, Refine & Export ------------------------------------------------------

def _pin_count(clip, armature):
    names = {bone.name for bone in armature.data.bones}
    return sum((t.name[:-5] if t.name.endswith(" tail") else t.name) in names for t in clip.tracking.tracks)


def draw_fit(layout, context):
    scene = context.scene
    layout.operator("contour_mocap.fit_initial_pose", icon="POSE_HLT")
    armature, _ = _reference(context)
    if armature is not None and scene.active_clip is not None:
        pins = _pin_count(scene.active_clip, armature)
        layout.label(text=f"{pins} joint pins (clip tracks named after bones)" if pins
                     else "No joint pins: name clip tracks after bones to pin joints")
    sidebar = scene.contour_mocap_sidebar
    layout.prop(sidebar, "show_model_overlay")
    row = layout.row(align=True)
    row.active = sidebar.show_model_overlay
    row.prop(sidebar, "show_model_bones")
    row.prop(sidebar, "model_overlay_color", text="")


def _flagged(layout, scene):
    frames = flagged_frames(scene)
    if frames:
        shown = ", ".join(map(str, frames[:8])) + (" ..." if len(frames) > 8 else "")
        layout.label(text=f"Poor fit on {len(frames)} frames: {shown}", icon="ERROR")


def _tracking_button(layout, sidebar, idname, icon):
    """A Track or Propagate button carrying the sidebar's frame count and motion options."""
    button = layout.operator(idname, icon=icon)
    button.frame_count = sidebar.track_frames
    button.turns, button.depth = sidebar.track_turns, sidebar.track_depth
    button.leg_abduction = sidebar.track_leg_abduction
    button.relabel_legs = sidebar.track_relabel_legs


def draw_track(layout, context):
    sidebar = context.scene.contour_mocap_sidebar
    layout.prop(sidebar, "track_frames")
    column = layout.column(heading="Body Can", align=True)
    column.prop(sidebar, "track_turns")
    column.prop(sidebar, "track_depth")
    column.prop(sidebar, "track_leg_abduction")
    layout.prop(sidebar, "track_relabel_legs")
    _tracking_button(layout, sidebar, "contour_mocap.track_forward", "PLAY")
    _flagged(layout, context.scene)


def draw_refine_export(layout, context):
    sidebar = context.scene.contour_mocap_sidebar
    layout.label(text="Fix a pose, key it, then:")
    _tracking_button(layout, sidebar, "contour_mocap.propagate_correction", "ANIM")
    column = _column(layout, "Export the action")
    column.operator("contour_mocap.export_amc", text="Acclaim Motion (.amc)")
    column.operator("export_anim.bvh", text="BVH (.bvh)")
    column.operator("export_scene.fbx", text="FBX (.fbx)")
    column.operator("export_scene.gltf", text="glTF (.glb/.gltf)")


# --- Panel classes ---------------------------------------------------------------------------

# (name, label, draw, parent, closed by default), in workflow order; parents before children.
LAYOUT = (
    ("footage", "Footage & Segmentation", draw_footage, None, False),
    ("mask_options", "Mask Cache & Display", draw_mask_options, "footage", True),
    ("camera", "Camera & Scene", draw_camera, None, False),
    ("solve_options", "Solve Settings", draw_solve_options, "camera", True),
    ("reference", "Reference Model", draw_reference, None, False),
    ("active_bone", "Active Bone", draw_active_bone, "reference", False),
    ("model_files", "Files", draw_model_files, "reference", True),
    ("fit", "Initial Fit", draw_fit, None, False),
    ("track", "Track", draw_track, None, False),
    ("refine_export", "Refine & Export", draw_refine_export, None, False),
)
SPACES = (("CLIP_EDITOR", "clip"), ("VIEW_3D", "view3d"))


def _drawing(draw):
    def panel_draw(self, context):
        draw(self.layout, context)
    return panel_draw


def _panels(space, prefix):
    classes = []
    for name, label, draw, parent, closed in LAYOUT:
        attributes = {
            "bl_idname": f"CONTOUR_MOCAP_PT_{prefix}_{name}",
            "bl_label": label,
            "bl_space_type": space,
            "bl_region_type": "UI",
            "bl_category": "Mocap",
            "bl_options": {"DEFAULT_CLOSED"} if closed else set(),
            "draw": _drawing(draw),
        }
        if parent is not None:
            attributes["bl_parent_id"] = f"CONTOUR_MOCAP_PT_{prefix}_{parent}"
        classes.append(type(attributes["bl_idname"], (bpy.types.Panel,), attributes))
    return classes


classes = tuple(cls for space, prefix in SPACES for cls in _panels(space, prefix))
register, unregister = bpy.utils.register_classes_factory(classes)
