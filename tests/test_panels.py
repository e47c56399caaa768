"""The Mocap sidebar and the model-contour overlay, in bpy.

How panels are drawn headless (bpy 5.0.1 is always in background mode): Blender's own routes to
a panel's draw crash or refuse here (`wm.call_panel`, `popup_menu`, `popover` segfault with no
window event state; `wm.redraw_timer` and screenshots poll False). What does work is
`window_manager.popmenu_begin__internal()` inside a `temp_override` of a real Clip Editor or 3D
Viewport area of `windows[0]`: it returns a real UILayout of a popup block that is never shown
(ending it segfaults, so it is left open: a few bytes leak at exit). Each panel's own `draw`
runs into that layout with the override's context (a Panel instance cannot be constructed, so
`self` is a holder of the real layout), and `UILayout.introspect()` lists what was drawn: each
button's operator call, each property's RNA path and tooltip. Unknown operators and properties
are not exceptions in Blender (it prints `rna_uiItemO/rna_uiItemR` to stdout and skips the item),
so the output is checked too. Tooltips are read from each property's RNA description (introspect's `tip` is
empty for enum menus).
"""

import ctypes
import re
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from conftest import data_path

WORKFLOW = ["Footage & Segmentation", "Camera & Scene", "Reference Model", "Initial Fit", "Track",
            "Refine & Export"]
SHOWN_OPERATORS = {
    "contour_mocap.segment", "contour_mocap.solve_camera", "contour_mocap.import_tracks",
    "contour_mocap.set_fixed_camera", "contour_mocap.setup_scene", "contour_mocap.set_ground_from_tracks",
    "contour_mocap.add_default_dog", "contour_mocap.make_reference_model", "contour_mocap.import_asf",
    "contour_mocap.import_wgt", "contour_mocap.export_asf", "contour_mocap.export_wgt",
    "contour_mocap.fit_initial_pose", "contour_mocap.track_forward", "contour_mocap.propagate_correction",
    "contour_mocap.export_amc", "export_anim.bvh", "export_scene.fbx", "export_scene.gltf",
}
# Operators an empty scene can run (they need nothing); every other one shown must poll False
# there with a message saying what is missing.
NEED_NOTHING = {"contour_mocap.set_fixed_camera", "contour_mocap.add_default_dog", "contour_mocap.import_asf"}
# Polls without poll_message_set (their modules belong to others): strict xfail, so fixing one
# fails this test until it is removed from here.
NO_POLL_MESSAGE = set()
# Settings whose property has no description (others' PropertyGroups); no other may lack one.
NO_DESCRIPTION = set()


@pytest.fixture
def ui(blender):
    """Areas of windows[0]: the largest becomes a Clip Editor, the 3D Viewport stays."""
    bpy = blender
    window = bpy.context.window_manager.windows[0]
    areas = sorted(window.screen.areas, key=lambda a: a.width * a.height, reverse=True)
    view3d = next(a for a in areas if a.type == "VIEW_3D")
    clip = next(a for a in areas if a is not view3d)
    clip.type = "CLIP_EDITOR"
    return SimpleNamespace(bpy=bpy, window=window, areas={"CLIP_EDITOR": clip, "VIEW_3D": view3d})


def _override(ui, space):
    area = ui.areas[space]
    region = next(r for r in area.regions if r.type == "UI")
    return ui.bpy.context.temp_override(window=ui.window, screen=ui.window.screen, area=area, region=region,
                                        space_data=area.spaces.active)


def _items(tree):
    for item in tree:
        if "items" in item:
            yield from _items(item["items"])
        else:
            yield item


def draw_panels(ui, space, capfd):
    """{panel label: drawn items} for every Mocap panel of `space`, drawn by its own draw()."""
    from contour_mocap.panels import sidebar

    bpy = ui.bpy
    drawn = {}
    capfd.readouterr()
    with _override(ui, space):
        for panel in sidebar.classes:
            if panel.bl_space_type != space:
                continue
            layout = bpy.context.window_manager.popmenu_begin__internal(panel.bl_label, icon="NONE").layout
            panel.draw(SimpleNamespace(layout=layout), bpy.context)
            drawn[panel.bl_label] = list(_items(layout.introspect()))
    ctypes.CDLL(None).fflush(None)  # Blender prints them with C stdio, buffered
    captured = capfd.readouterr()
    errors = [line for line in (captured.out + captured.err).splitlines() if "rna_uiItem" in line]
    assert not errors, errors
    return drawn


def _operator_id(item):
    return re.match(r"bpy\.ops\.(\w+\.\w+)\(", item["operator"]).group(1)


def _check_items(bpy, drawn):
    """Every button's operator is registered, every property exists and has a tooltip."""
    operators, properties = set(), set()
    for items in drawn.values():
        for item in items:
            if "operator" in item:
                op_id = _operator_id(item)
                module, name = op_id.split(".")
                getattr(getattr(bpy.ops, module), name).get_rna_type()  # KeyError when not registered
                assert item["tip"], op_id
                operators.add(op_id)
            if "rna" in item:
                struct, prop = re.match(r"(\w+)\.(\w+)\[", item["rna"]).groups()
                owner = getattr(bpy.types, struct, None) or bpy.types.PropertyGroup.bl_rna_get_subclass_py(struct)
                assert prop in owner.bl_rna.properties, item["rna"]
                path = f"{struct}.{prop}"
                description = owner.bl_rna.properties[prop].description  # the tooltip (introspect misses enums')
                assert bool(description) != (path in NO_DESCRIPTION), f"{path}: tooltip {description!r}"
                properties.add(path)
    return operators, properties


def _labels(items):
    return [item["draw_string"] for item in items if item["type"] == 20]  # 20: a label


def test_panels_registered_in_workflow_order(ui):
    bpy = ui.bpy
    from contour_mocap.panels import sidebar

    for space in ("CLIP_EDITOR", "VIEW_3D"):
        panels = [p for p in sidebar.classes if p.bl_space_type == space]
        assert all(getattr(bpy.types, p.__name__).is_registered for p in panels)
        assert all(p.bl_category == "Mocap" and p.bl_region_type == "UI" for p in panels)
        assert [p.bl_label for p in panels if not getattr(p, "bl_parent_id", "")] == WORKFLOW
        ids = {p.__name__ for p in panels}
        assert all(p.bl_parent_id in ids for p in panels if getattr(p, "bl_parent_id", ""))


@pytest.mark.parametrize("space", ["CLIP_EDITOR", "VIEW_3D"])
def test_panels_draw_on_an_empty_scene(ui, space, capfd):
    drawn = draw_panels(ui, space, capfd)
    operators, _ = _check_items(ui.bpy, drawn)
    assert operators == SHOWN_OPERATORS
    assert "Open the footage in the Clip Editor" in _labels(drawn["Footage & Segmentation"])
    assert any("no reference model" in label for label in _labels(drawn["Reference Model"]))


def _capture_scene(bpy):
    first = data_path("davis2016_480p", "JPEGImages", "480p", "dog", "00000.jpg")
    scene = bpy.context.scene
    scene.active_clip = bpy.data.movieclips.load(str(first))
    assert bpy.ops.contour_mocap.set_fixed_camera(location=(0.25, -3.0, 0.45)) == {"FINISHED"}
    assert bpy.ops.contour_mocap.setup_scene(follow_solve=False) == {"FINISHED"}
    assert bpy.ops.contour_mocap.add_default_dog() == {"FINISHED"}
    armature = bpy.context.active_object
    armature.data.bones.active = armature.data.bones["lhumerus"]
    track = scene.active_clip.tracking.tracks.new(name="lforepaw", frame=1)
    track.markers.insert_frame(1, co=(0.5, 0.5))
    scene.timeline_markers.new("Contour Mocap: check", frame=3)
    return armature


@pytest.mark.parametrize("space", ["CLIP_EDITOR", "VIEW_3D"])
def test_panels_draw_with_footage_camera_and_reference_model(ui, space, capfd):
    bpy = ui.bpy
    armature = _capture_scene(bpy)
    segment = bpy.context.scene.active_clip.contour_mocap_segment
    seen = set()
    for source in ("MASK", "BOX", "STROKES"):
        segment.init_source = source
        segment.flagged = "4 7"
        drawn = draw_panels(ui, space, capfd)
        operators, properties = _check_items(bpy, drawn)
        assert operators == SHOWN_OPERATORS | {"buttons.directory_browse"}  # the mask cache's folder button
        seen |= properties
    assert {"CONTOUR_MOCAP_PG_segment.mask", "CONTOUR_MOCAP_PG_segment.box_min",
            "CONTOUR_MOCAP_PG_segment.keep_layer", "CONTOUR_MOCAP_PG_rig.mesh",
            "CONTOUR_MOCAP_PG_bone.component", "CONTOUR_MOCAP_PG_bone.locked", "CONTOUR_MOCAP_PG_bone.mirror",
            "CONTOUR_MOCAP_PG_sidebar.show_model_overlay", "CONTOUR_MOCAP_PG_sidebar.track_frames",
            "CONTOUR_MOCAP_PG_sidebar.track_turns", "CONTOUR_MOCAP_PG_sidebar.track_depth",
            "CONTOUR_MOCAP_PG_sidebar.track_relabel_legs"} <= seen
    settings = [b.contour_mocap for b in armature.data.bones]
    summary = (f"{len(settings)} bones, {sum(s.locked for s in settings)} locked, "
               f"{sum(bool(s.mirror) for s in settings) // 2} symmetric pairs")
    assert summary in _labels(drawn["Reference Model"])
    assert "Left Foreleg: 5 bones" in _labels(drawn["Reference Model"])
    assert "lhumerus" in [i["draw_string"] for i in drawn["Active Bone"]]
    mirror = next(i for i in drawn["Active Bone"] if i.get("rna", "").startswith("CONTOUR_MOCAP_PG_bone.mirror"))
    assert mirror["draw_string"] == "rhumerus"
    assert "1 joint pins (clip tracks named after bones)" in _labels(drawn["Initial Fit"])
    assert "Poor fit on 1 frames: 3" in _labels(drawn["Track"])
    assert "Check frames 4 7" in _labels(drawn["Footage & Segmentation"])
    bpy.context.scene.contour_mocap_sidebar.track_frames = 12
    bpy.context.scene.contour_mocap_sidebar.track_turns = False
    drawn = draw_panels(ui, space, capfd)
    buttons = [i.get("operator") for i in drawn["Track"] if i.get("operator")]
    assert any(b.startswith("bpy.ops.contour_mocap.track_forward(") and "frame_count=12" in b and "turns=False" in b
               for b in buttons), buttons


def _poll_cases():
    for op_id in sorted(SHOWN_OPERATORS - NEED_NOTHING):
        if not op_id.startswith("contour_mocap."):
            continue
        marks = [pytest.mark.xfail(strict=True, reason="poll without a message")] if op_id in NO_POLL_MESSAGE else []
        yield pytest.param(op_id, marks=marks)


@pytest.mark.parametrize("op_id", list(_poll_cases()))
def test_greyed_out_buttons_say_what_is_missing(ui, op_id):
    bpy = ui.bpy
    operator = getattr(bpy.ops.contour_mocap, op_id.split(".")[1])
    with _override(ui, "CLIP_EDITOR"):
        assert not operator.poll()
        with pytest.raises(RuntimeError) as error:
            operator()
    message = str(error.value).split(".poll()", 1)[1].strip()
    assert message and message != "failed, context is incorrect", message


@pytest.mark.parametrize("op_id", sorted(NEED_NOTHING))
def test_buttons_that_need_nothing_are_enabled_on_an_empty_scene(ui, op_id):
    with _override(ui, "CLIP_EDITOR"):
        assert getattr(ui.bpy.ops.contour_mocap, op_id.split(".")[1]).poll()


# --- the model-contour overlay ----------------------------------------------------------------

def _posed_dog(bpy):
    from contour_mocap.panels import model_overlay

    model_overlay.forget()  # its load_post handler does this in the UI; none is registered headless
    armature = _capture_scene(bpy)
    for name, angle in (("lhumerus", 0.6), ("rfemur", -0.5), ("upperneck", 0.3), ("tail2", 0.4)):
        bone = armature.pose.bones[name]
        bone.rotation_mode = "XYZ"
        bone.rotation_euler = (angle, 0.2, 0.0)
    bpy.context.view_layer.update()
    return armature


def _iou(a, b):
    return float((a & b).sum() / (a | b).sum())


def test_overlay_outline_is_the_silhouette_blender_deforms(blender):
    bpy = blender
    from contour_mocap.core.fit import silhouette_of
    from contour_mocap.core.silhouette import project, rasterize
    from contour_mocap.core.skeleton import forward_kinematics
    from contour_mocap.operators import camera_bridge, rig_bridge
    from contour_mocap.panels.model_overlay import model_for
    from contour_mocap.panels.overlay_geometry import overlay_geometry

    armature = _posed_dog(bpy)
    scene = bpy.context.scene
    width, height = camera_bridge.render_size(scene)
    P = camera_bridge.projection_for_frame(scene, scene.camera, scene.frame_current)
    model = model_for(armature)
    basis = rig_bridge.pose_basis(armature, model.skeleton)
    geometry = overlay_geometry(model, basis, P, (height, width))

    filled = np.zeros((height, width), np.uint8)
    cv2.fillPoly(filled, [np.round(line - 0.5).astype(np.int32) for line in geometry.outlines], 1)
    filled = filled.astype(bool)
    world = forward_kinematics(model.skeleton, basis, root=model.armature_matrix)
    silhouette = silhouette_of(model, world, P, (height, width))
    assert 1000 < silhouette.sum() < 0.5 * silhouette.size  # the dog is in view, not filling it
    # the outline encloses the silhouette's outer shape (holes are not outlined)
    assert _iou(filled, silhouette) > 0.99
    assert not (silhouette & ~filled).any()

    # Blender as the oracle: its Armature modifier deforms the skin that the outline follows
    skin = armature.contour_mocap_rig.mesh
    vertices = rig_bridge.evaluated_vertices(skin, bpy.context.evaluated_depsgraph_get(), np.array(skin.matrix_world))
    blender_mask = rasterize(project(P, vertices)[0][rig_bridge.mesh_triangles(skin.data)], (height, width))
    assert _iou(filled, blender_mask) > 0.98

    heads = np.array([armature.matrix_world @ armature.pose.bones[name].head for name in model.skeleton.names])
    tails = np.array([armature.matrix_world @ armature.pose.bones[name].tail for name in model.skeleton.names])
    deform = np.asarray(model.skeleton.deform, bool)
    np.testing.assert_allclose(geometry.bones[:, 0], project(P, heads)[0][deform], atol=1e-3)
    np.testing.assert_allclose(geometry.bones[:, 1], project(P, tails)[0][deform], atol=1e-3)


def test_overlay_model_is_cached_until_the_rig_changes(blender):
    bpy = blender
    from contour_mocap.panels import model_overlay

    armature = _posed_dog(bpy)
    model = model_overlay.model_for(armature)
    armature.pose.bones["lhumerus"].rotation_euler.x += 0.3
    bpy.context.view_layer.update()
    assert model_overlay.model_for(armature) is model  # a pose is not a rig change
    armature.location.x += 0.1
    bpy.context.view_layer.update()
    moved = model_overlay.model_for(armature)
    assert moved is not model and np.allclose(moved.armature_matrix[:3, 3], [0.1, 0, 0])
    handlers = bpy.app.handlers.depsgraph_update_post
    handlers.append(model_overlay._on_depsgraph_update)
    try:
        skin = armature.contour_mocap_rig.mesh
        skin.data.vertices[0].co.x += 0.05
        skin.data.update()
        bpy.context.evaluated_depsgraph_get().update()
    finally:
        handlers.remove(model_overlay._on_depsgraph_update)
    edited = model_overlay.model_for(armature)
    assert edited is not moved and edited.rest_vertices[0, 0] == pytest.approx(moved.rest_vertices[0, 0] + 0.05)


def test_overlay_lines_recomputed_only_when_pose_or_frame_changes(blender):
    bpy = blender
    from contour_mocap.panels import model_overlay

    model_overlay.forget()
    assert model_overlay.current_lines(bpy.context) is None  # no reference model, no camera
    armature = _posed_dog(bpy)
    first = model_overlay.current_lines(bpy.context)
    outline, bones = first
    assert len(outline) > 100 and np.all((outline > 0) & (outline < 1))
    assert model_overlay.current_lines(bpy.context) is first       # nothing changed: cached
    model_overlay._on_depsgraph_update(bpy.context.scene, bpy.context.evaluated_depsgraph_get())
    assert model_overlay.current_lines(bpy.context) is first       # an update that moved nothing
    armature.pose.bones["lhumerus"].rotation_euler.x += 0.5
    bpy.context.view_layer.update()
    model_overlay._on_frame_change(bpy.context.scene)
    moved = model_overlay.current_lines(bpy.context)
    assert moved is not first and not np.allclose(moved[1], bones)


def test_no_draw_handler_in_background(blender):
    from contour_mocap.panels import model_overlay

    assert blender.app.background and model_overlay._handle is None
    assert model_overlay._on_depsgraph_update not in blender.app.handlers.depsgraph_update_post
