"""Projects move, caches go missing, and .blend files pass through Blender without the extension.

- Every path the extension stores is relative to the .blend, so a project folder moved
  elsewhere opens and tracks as before.
- A mask cache whose frame masks are gone is rebuilt from its key masks (keys/: the start mask
  and the artist's corrections) by re-segmenting, bit for bit what the first run wrote; with the
  key masks gone too the artist is told to run Segment Subject.
- A .blend saved with the extension, opened and saved again in a Blender without it, then opened
  with it, has lost nothing (bone, rig and clip settings, tracked-key records, keys).
"""

import shutil
from pathlib import Path

import bpy
import pytest

import conftest
from capture_project import BLEND, capture_template, ensure_registered, open_copy, project  # noqa: F401
from scene_state import diff, rna_dump, snapshot
from contour_mocap.operators import tracked_keys


def _cache(clip):
    return Path(bpy.path.abspath(clip.contour_mocap_segment.cache_dir))


def _stored_paths():
    """Every file or folder path the extension's settings hold, by owner."""
    owners = [(clip.name, clip.contour_mocap_segment) for clip in bpy.data.movieclips]
    owners += [(scene.name, scene.contour_mocap_camera) for scene in bpy.data.scenes]
    owners += [(obj.name, obj.contour_mocap_rig) for obj in bpy.data.objects]
    paths = []
    for owner, settings in owners:
        for prop in settings.bl_rna.properties:
            if prop.type == "STRING" and prop.subtype in {"FILE_PATH", "DIR_PATH", "FILE_NAME"}:
                paths.append((owner, prop.identifier, getattr(settings, prop.identifier)))
    return paths


def test_a_moved_project_folder_still_tracks(project, tmp_path):
    scene = bpy.context.scene
    stored = _stored_paths()
    assert stored, "the extension stores the mask cache folder"
    for owner, name, value in stored:
        assert value == "" or value.startswith("//"), f"{owner}.{name} = {value!r} is not relative to the .blend"
    assert scene.active_clip.filepath.startswith("//")
    bpy.ops.wm.save_mainfile()
    moved = shutil.move(str(project), str(tmp_path / "elsewhere" / "renamed"))
    bpy.ops.wm.open_mainfile(filepath=str(Path(moved) / BLEND))
    scene = bpy.context.scene
    assert _cache(scene.active_clip).is_relative_to(Path(moved))
    armature = next(o for o in scene.objects if o.type == "ARMATURE")
    bpy.context.view_layer.objects.active = armature
    start = scene.frame_current
    assert bpy.ops.contour_mocap.track_forward(frame_count=1) == {"FINISHED"}
    assert start + 1 in tracked_keys.keyed_frames(armature)


def _frame_masks(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.glob("*.png"))}


def test_missing_frame_masks_are_rebuilt_from_the_key_masks(project):
    scene = bpy.context.scene
    cache = _cache(scene.active_clip)
    first_run = _frame_masks(cache)
    assert first_run and list((cache / "keys").glob("*.png")), "the project's cache holds frame and key masks"
    for png in cache.glob("*.png"):
        png.unlink()
    bpy.context.view_layer.objects.active = next(o for o in scene.objects if o.type == "ARMATURE")
    assert bpy.ops.contour_mocap.track_forward(frame_count=1) == {"FINISHED"}
    assert _frame_masks(cache) == first_run


def test_a_cache_without_key_masks_asks_for_segmentation(project):
    scene = bpy.context.scene
    shutil.rmtree(_cache(scene.active_clip))
    bpy.context.view_layer.objects.active = next(o for o in scene.objects if o.type == "ARMATURE")
    with pytest.raises(RuntimeError, match=r"no key masks to rebuild it from\): run Segment Subject"):
        bpy.ops.contour_mocap.track_forward(frame_count=1)


def test_a_blend_through_blender_without_the_extension_loses_nothing(project):
    import contour_mocap

    scene = bpy.context.scene
    armature = next(o for o in scene.objects if o.type == "ARMATURE")
    bpy.context.view_layer.objects.active = armature
    assert bpy.ops.contour_mocap.track_forward(frame_count=2) == {"FINISHED"}
    bone = armature.pose.bones[3]
    scene.frame_set(scene.frame_current + 5)
    bone.keyframe_insert("rotation_quaternion" if bone.rotation_mode == "QUATERNION" else "rotation_euler")
    scene.active_clip.contour_mocap_segment.overlay_opacity = 0.7
    scene.active_clip.contour_mocap_segment.flagged = "3, 4"
    armature.data.bones[2].contour_mocap.locked = not armature.data.bones[2].contour_mocap.locked
    path, name = project / BLEND, armature.name
    bpy.ops.wm.save_mainfile()
    bpy.ops.wm.open_mainfile(filepath=str(path))
    before = snapshot()
    action = bpy.data.actions[tracked_keys.ACTION_NAME]
    assert action[tracked_keys.RECORD], "the tracked-key record is there to lose"
    assert rna_dump(bpy.data.objects[name].contour_mocap_rig)["is_reference"]

    contour_mocap.unregister()
    conftest._registered = False
    try:
        assert not hasattr(bpy.types.MovieClip, "contour_mocap_segment")
        bpy.ops.wm.open_mainfile(filepath=str(path))
        without = snapshot(settings=False)
        bpy.ops.wm.save_mainfile()
    finally:
        ensure_registered()
    bpy.ops.wm.open_mainfile(filepath=str(path))
    after = snapshot()
    assert not diff(before, after), diff(before, after)
    # Without the extension, Blender saw the same keys, records and custom properties.
    assert not diff(without, snapshot(settings=False))
