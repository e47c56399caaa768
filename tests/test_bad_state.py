"""Every operator of the extension, given a bad state, refuses with a message that says what to do
(an error report with CANCELLED, or a greyed-out button whose poll message says what is missing)
and leaves every datablock exactly as it was (tests/scene_state.py compares them bit for bit)."""

import shutil

import numpy as np
import pytest

from capture_project import capture_template, project  # noqa: F401 (fixtures)
from conftest import data_path
from scene_state import diff, snapshot

CMU_ASF = ("acclaim_asf_amc", "cmu_subject01", "01.asf")


def refuses(operator, *words, **options):
    """Run `operator`; it must refuse with a message holding `words`, changing nothing."""
    before = snapshot()
    with pytest.raises(RuntimeError) as refused:
        result = operator(**options)
        pytest.fail(f"{operator} returned {result} without an error")
    message = str(refused.value)
    for word in words:
        assert word.lower() in message.lower(), message
    changed = diff(before, snapshot())
    assert not changed, f"{operator} changed the scene while refusing ({message.strip()}): {changed}"
    return message


def greyed_out(operator, *words):
    message = refuses(operator, *words)
    assert ".poll()" in message, message


# --- No clip, no armature, no mesh: greyed out, the poll message says what is missing ---------

CLIP_OPERATORS = ["solve_camera", "import_tracks", "setup_scene", "set_ground_from_tracks", "segment",
                  "fit_initial_pose", "track_forward", "propagate_correction"]


@pytest.mark.parametrize("name", CLIP_OPERATORS)
def test_without_a_clip_clip_operators_are_greyed_out(blender, name):
    greyed_out(getattr(blender.ops.contour_mocap, name), "open the footage")


@pytest.mark.parametrize("name", ["import_amc", "export_asf", "export_amc"])
def test_without_an_asf_armature_acclaim_operators_are_greyed_out(blender, name):
    greyed_out(getattr(blender.ops.contour_mocap, name), "armature imported from an asf")


@pytest.mark.parametrize("name", ["import_wgt", "export_wgt"])
def test_without_a_mesh_weight_operators_are_greyed_out(blender, name):
    greyed_out(getattr(blender.ops.contour_mocap, name), "mesh")


def test_without_an_armature_make_reference_model_is_greyed_out(blender):
    greyed_out(blender.ops.contour_mocap.make_reference_model, "armature")


def test_add_default_dog_outside_object_mode_is_greyed_out(blender):
    blender.ops.mesh.primitive_cube_add()
    blender.ops.object.mode_set(mode="EDIT")
    greyed_out(blender.ops.contour_mocap.add_default_dog, "object mode")


def test_with_a_clip_but_no_reference_model_tracking_is_greyed_out(project):
    import bpy

    for obj in list(bpy.data.objects):
        if obj.type == "ARMATURE":
            obj.contour_mocap_rig.is_reference = False
    for name in ("fit_initial_pose", "track_forward", "propagate_correction"):
        greyed_out(getattr(bpy.ops.contour_mocap, name), "reference model")


# --- Files: missing, damaged, not matching the scene --------------------------------------------

def _asf_armature(bpy):
    bpy.ops.contour_mocap.import_asf(filepath=str(data_path(*CMU_ASF)))
    return bpy.context.active_object


def test_import_asf_missing_or_damaged_file(blender, tmp_path):
    refuses(blender.ops.contour_mocap.import_asf, "no such file", filepath=str(tmp_path / "none.asf"))
    damaged = tmp_path / "damaged.asf"
    damaged.write_text(data_path(*CMU_ASF).read_text()[:3000] + "\n  begin\n    id x\n")
    refuses(blender.ops.contour_mocap.import_asf, "damaged.asf:", filepath=str(damaged))


def test_import_amc_damaged_or_for_another_skeleton(blender, tmp_path):
    _asf_armature(blender)
    lines = data_path("acclaim_asf_amc", "cmu_subject01", "01_01.amc").read_text().splitlines()
    damaged = tmp_path / "damaged.amc"
    damaged.write_text("\n".join(lines[:40] + ["lfemur 1 2 three"] + lines[40:80]) + "\n")
    refuses(blender.ops.contour_mocap.import_amc, "damaged.amc:41:", filepath=str(damaged))
    other = data_path("acclaim_asf_amc", "endorphin_naturalmotion", "walking.amc")
    refuses(blender.ops.contour_mocap.import_amc, "walking.amc", filepath=str(other))


def test_export_to_an_unwritable_place(blender, tmp_path):
    _asf_armature(blender)
    (tmp_path / "folder.asf").mkdir()
    refuses(blender.ops.contour_mocap.export_asf, filepath=str(tmp_path / "folder.asf"))
    refuses(blender.ops.contour_mocap.export_amc, filepath=str(tmp_path / "missing" / "motion.amc"))


def _mesh_on(bpy, armature):
    bpy.ops.object.select_all(action="DESELECT")
    bpy.ops.mesh.primitive_cube_add()
    cube = bpy.context.active_object
    armature.select_set(True)
    return cube


def test_import_wgt_not_matching_the_mesh(blender, tmp_path):
    armature = _asf_armature(blender)
    _mesh_on(blender, armature)
    # Right bones, wrong vertex count (the cube has 8).
    wrong = tmp_path / "three.wgt"
    wrong.write_text("WGT 1\njoints 2\nlfemur\nltibia\nvertices 3\nlfemur 1\nltibia 1\nlfemur 0.5 ltibia 0.5\n")
    refuses(blender.ops.contour_mocap.import_wgt, "vertices", filepath=str(wrong))
    unknown = tmp_path / "unknown.wgt"
    unknown.write_text("WGT 1\njoints 1\nwing\nvertices 8\n" + "wing 1\n" * 8)
    refuses(blender.ops.contour_mocap.import_wgt, "wing", filepath=str(unknown))


def test_export_wgt_of_a_mesh_without_weights(blender, tmp_path):
    armature = _asf_armature(blender)
    _mesh_on(blender, armature)
    target = tmp_path / "cube.wgt"
    refuses(blender.ops.contour_mocap.export_wgt, "no vertex groups", filepath=str(target))
    assert not target.exists()


def test_make_reference_model_without_a_skinned_mesh(blender):
    armature = _asf_armature(blender)
    refuses(blender.ops.contour_mocap.make_reference_model, "armature modifier")
    cube = _mesh_on(blender, armature)     # skinned by a modifier, but no vertex groups (no weights)
    cube.modifiers.new("Armature", "ARMATURE").object = armature
    blender.context.view_layer.objects.active = armature
    refuses(blender.ops.contour_mocap.make_reference_model, "weight")


# --- A capture scene in a bad state --------------------------------------------------------------

def _cache(bpy):
    clip = bpy.context.scene.active_clip
    return clip, __import__("pathlib").Path(bpy.path.abspath(clip.contour_mocap_segment.cache_dir))


def test_import_tracks_missing_or_damaged(project):
    import bpy

    refuses(bpy.ops.contour_mocap.import_tracks, "no such file", filepath=str(project / "none.csv"))
    damaged = project / "tracks.csv"
    damaged.write_text("track,frame,x,y\nt1,1,10,20\nt1,two,11,21\n")
    refuses(bpy.ops.contour_mocap.import_tracks, "tracks.csv:", filepath=str(damaged))


def test_set_ground_without_three_selected_solved_tracks(project):
    import bpy

    refuses(bpy.ops.contour_mocap.set_ground_from_tracks, "track")


def test_solve_camera_on_footage_without_features(blender, tmp_path):
    import cv2

    folder = tmp_path / "flat"
    folder.mkdir()
    for i in range(8):
        cv2.imwrite(str(folder / f"{i:04d}.png"), np.full((120, 160, 3), 90, np.uint8))
    clip = blender.data.movieclips.load(str(folder / "0000.png"))
    blender.context.scene.active_clip = clip
    refuses(blender.ops.contour_mocap.solve_camera, "track")


def test_segment_bad_states(project):
    import bpy

    settings = bpy.context.scene.active_clip.contour_mocap_segment
    start = settings.frame_start
    settings.frame_start = 100
    refuses(bpy.ops.contour_mocap.segment, "outside clip")
    settings.frame_start = start
    settings.frame_end = start - 1 if start > 1 else 0
    if settings.frame_end:
        refuses(bpy.ops.contour_mocap.segment, "before the start")
    settings.frame_end = 0
    settings.mask = None
    refuses(bpy.ops.contour_mocap.segment, "mask datablock")
    settings.init_source = "STROKES"
    refuses(bpy.ops.contour_mocap.segment, "strokes")
    bpy.context.scene.frame_set(5)
    refuses(bpy.ops.contour_mocap.segment, "strokes", correct=True)


def test_segment_in_an_unsaved_blend(project):
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    clip = bpy.data.movieclips.load(str(project / "footage" / "demo@12@320x180" / "frames" / "00000.png"))
    bpy.context.scene.active_clip = clip
    refuses(bpy.ops.contour_mocap.segment, "save the .blend")


def test_correction_of_a_frame_never_segmented(project):
    import bpy

    clip, cache = _cache(bpy)
    shutil.rmtree(cache)
    bpy.context.scene.frame_set(4)
    refuses(bpy.ops.contour_mocap.segment, "segment it first", correct=True)


def test_tracking_with_missing_masks(project):
    import bpy

    clip, cache = _cache(bpy)
    shutil.rmtree(cache)
    refuses(bpy.ops.contour_mocap.fit_initial_pose, "segment subject")
    refuses(bpy.ops.contour_mocap.track_forward, "segment subject", frame_count=2)


def test_tracking_with_a_stale_mask(project):
    """A mask left from footage of another size (e.g. the clip was replaced) is refused by size."""
    import cv2
    import bpy

    clip, cache = _cache(bpy)
    frame = bpy.context.scene.frame_current
    for png in cache.glob("*.png"):
        cv2.imwrite(str(png), np.zeros((90, 160), np.uint8))
    refuses(bpy.ops.contour_mocap.fit_initial_pose, "320x180")
    refuses(bpy.ops.contour_mocap.track_forward, "320x180", frame_count=2)
    assert bpy.context.scene.frame_current == frame


def test_tracking_where_the_subject_is_lost(project):
    """An empty mask on the first frame to track: nothing tracked, nothing keyed."""
    import cv2
    import bpy

    clip, cache = _cache(bpy)
    frame = bpy.context.scene.frame_current
    names = sorted(p.stem for p in cache.glob("*.png"))
    cv2.imwrite(str(cache / f"{names[frame - clip.frame_start + 1]}.png"), np.zeros((180, 320), np.uint8))
    refuses(bpy.ops.contour_mocap.track_forward, "empty", frame_count=1)


def test_tracking_outside_the_clip(project):
    import bpy

    clip = bpy.context.scene.active_clip
    bpy.context.scene.frame_set(clip.frame_start + clip.frame_duration + 5)
    refuses(bpy.ops.contour_mocap.fit_initial_pose, "outside clip")
    refuses(bpy.ops.contour_mocap.track_forward, "outside clip")
    bpy.context.scene.frame_set(clip.frame_start + clip.frame_duration - 1)
    refuses(bpy.ops.contour_mocap.track_forward, "no frames to track")


def test_tracking_without_a_camera_or_with_another_render_size(project):
    import bpy

    scene = bpy.context.scene
    scene.render.resolution_x = 640
    refuses(bpy.ops.contour_mocap.track_forward, "set up capture scene", frame_count=1)
    scene.render.resolution_x = 320
    scene.camera = None
    refuses(bpy.ops.contour_mocap.fit_initial_pose, "no camera")


def test_propagate_from_a_frame_the_artist_did_not_key(project):
    import bpy

    refuses(bpy.ops.contour_mocap.propagate_correction, "key it first")


def test_several_reference_models_none_active(project):
    import bpy

    armature = bpy.context.view_layer.objects.active
    twin = armature.copy()
    bpy.context.scene.collection.objects.link(twin)
    bpy.context.view_layer.objects.active = None
    refuses(bpy.ops.contour_mocap.track_forward, "several reference models", frame_count=1)


def test_a_rig_without_legs(project):
    """A reference model whose leg bones were taken out of the components: the tracker needs legs."""
    import bpy

    from contour_mocap.properties import COMPONENT_ITEMS

    legs = {identifier for identifier, _, _ in COMPONENT_ITEMS[2:6]}
    armature = bpy.context.view_layer.objects.active
    assert any(bone.contour_mocap.component in legs for bone in armature.data.bones)
    for bone in armature.data.bones:
        if bone.contour_mocap.component in legs:
            bone.contour_mocap.component = "NONE"
    refuses(bpy.ops.contour_mocap.fit_initial_pose, "foreleg", "four legs")
    refuses(bpy.ops.contour_mocap.track_forward, "hind leg", frame_count=1)


def _extension_operators(bpy):
    return sorted(name[len("CONTOUR_MOCAP_OT_"):] for name in dir(bpy.types) if name.startswith("CONTOUR_MOCAP_OT_"))


def test_every_operator_in_an_empty_scene_works_or_refuses_cleanly(blender):
    """Operators added later are covered too: each either finishes (those that need nothing,
    like Add Default Dog) or refuses with a message and changes nothing."""
    names = _extension_operators(blender)
    assert set(CLIP_OPERATORS) <= set(names) and "add_default_dog" in names
    for name in names:
        blender.ops.wm.read_factory_settings(use_empty=True)
        operator = getattr(blender.ops.contour_mocap, name)
        before = snapshot()
        try:
            result = operator()
        except RuntimeError as refused:
            message = str(refused).split(".poll()")[-1].replace("Error:", "").strip()
            assert len(message) > 10, f"{name} refused without saying why: {refused}"
            assert not diff(before, snapshot()), f"{name} changed the scene while refusing"
            continue
        assert result == {"FINISHED"} or not diff(before, snapshot()), f"{name} returned {result} and changed the scene"
