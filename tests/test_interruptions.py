"""An error or Esc part-way through Segment Subject, Track Forward or Propagate Correction keeps
every finished frame whole (its mask file, all of its keys) and writes nothing of the frame it
stopped at or later; running again resumes.

The faults are real where they can be: a footage frame or a cached mask that cannot be read any
more. An unexpected error inside the tracker is injected by making the real solver's step raise
on its Nth call. Esc cannot be pressed headless (modal timers do not fire), so the tests drive
the same methods the modal handler calls (_prepare, _step, _finish(stopped=True)).
"""

from pathlib import Path

import numpy as np
import pytest

from capture_project import capture_template, project  # noqa: F401 (fixtures)
from contour_mocap.core.track_run import SOLVERS
from contour_mocap.operators import tracked_keys
from contour_mocap.operators.segment import CONTOUR_MOCAP_OT_segment
from contour_mocap.operators.tracking import CONTOUR_MOCAP_OT_track_forward, _TrackingOperator


def _cache(bpy):
    clip = bpy.context.scene.active_clip
    return Path(bpy.path.abspath(clip.contour_mocap_segment.cache_dir))


def _frames(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.glob("*.png"))}


def _no_debris(folder):
    """No staging folder and no temporary file is left in the cache."""
    hidden = [p.name for p in folder.rglob(".*")]
    assert not hidden, hidden


def _footage(project):
    return project / "footage" / "demo@12@320x180" / "frames"


def test_segment_error_keeps_finished_masks_and_a_rerun_completes(project):
    import bpy

    cache = _cache(bpy)
    complete = _frames(cache)          # the uninterrupted run that built the project
    assert len(complete) == 12
    for png in cache.glob("*.png"):
        png.unlink()
    broken = _footage(project) / "00007.png"
    good = broken.read_bytes()
    broken.write_bytes(b"not a png")   # the footage frame becomes unreadable mid-run
    with pytest.raises(RuntimeError, match="stopped at an error after 7 frames"):
        bpy.ops.contour_mocap.segment()
    kept = _frames(cache)
    assert sorted(kept) == [f"{i:05d}.png" for i in range(7)]
    assert all(kept[name] == complete[name] for name in kept), "a kept mask differs from the uninterrupted run's"
    _no_debris(cache)
    broken.write_bytes(good)
    assert bpy.ops.contour_mocap.segment() == {"FINISHED"}
    assert _frames(cache) == complete
    _no_debris(cache)


class _Reports:
    def report(self, level, message):
        self.reports = getattr(self, "reports", []) + [(set(level), message)]


class _SegmentDriver(_Reports):
    """The segment operator's own methods, driven as its modal handler drives them."""
    correct = False
    _prepare = CONTOUR_MOCAP_OT_segment._prepare
    _step = CONTOUR_MOCAP_OT_segment._step
    _finish = CONTOUR_MOCAP_OT_segment._finish


def test_segment_esc_keeps_finished_masks(project):
    import bpy

    cache = _cache(bpy)
    complete = _frames(cache)
    for png in cache.glob("*.png"):
        png.unlink()
    driver = _SegmentDriver()
    assert driver._prepare(bpy.context)
    while driver._run.done < 4:  # the first steps read the clip's background
        assert driver._step(bpy.context)
    assert driver._finish(bpy.context, stopped=True) == {"FINISHED"}
    assert "(stopped)" in driver.reports[-1][1]
    kept = _frames(cache)
    assert sorted(kept) == [f"{i:05d}.png" for i in range(4)]
    assert all(kept[name] == complete[name] for name in kept)
    _no_debris(cache)


# --- Tracking ---------------------------------------------------------------------------------

def pose_keys(armature):
    """{frame: {(data_path, index), ...}} of the pose keys, plus the fit-score frames."""
    channelbag = tracked_keys._channelbag(armature)
    by_frame, scores = {}, set()
    if channelbag is None:
        return by_frame, scores
    for curve in channelbag.fcurves:
        for key in curve.keyframe_points:
            frame = int(round(key.co[0]))
            if curve.data_path.startswith("pose.bones"):
                by_frame.setdefault(frame, set()).add((curve.data_path, curve.array_index))
            elif tracked_keys.FIT_SCORE in curve.data_path:
                scores.add(frame)
    return by_frame, scores


def assert_whole(armature, frames, absent, one_run=True):
    """Each of `frames` is keyed on every channel of every bone keyed there, with its fit score
    (and, for frames of one run, on the same channels: the bones that run moved); `absent`
    frames carry no key at all."""
    by_frame, scores = pose_keys(armature)
    for frame in frames:
        assert frame in by_frame and frame in scores, f"frame {frame} was not keyed"
        channels = by_frame[frame]
        paths = {path for path, _ in channels}
        for path in paths:
            width = 4 if path.endswith("rotation_quaternion") else 3
            assert {(path, i) for i in range(width)} <= channels, f"frame {frame}: {path} half-keyed"
    assert not one_run or len({frozenset(by_frame[f]) for f in frames}) == 1, "the tracked frames are keyed on different channels"
    for frame in absent:
        assert frame not in by_frame and frame not in scores, f"frame {frame} was keyed after the stop"


def _armature(bpy):
    return bpy.context.view_layer.objects.active


def _mask_file(bpy, frame):
    clip = bpy.context.scene.active_clip
    return _cache(bpy) / f"{frame - clip.frame_start:05d}.png"


def test_track_stops_at_an_unreadable_mask_keeps_finished_frames_and_resumes(project):
    import bpy

    scene, armature = bpy.context.scene, _armature(bpy)
    start = scene.frame_current
    broken = _mask_file(bpy, start + 3)
    good = broken.read_bytes()
    broken.write_bytes(good[: len(good) // 3])          # a truncated PNG
    with pytest.raises(RuntimeError, match=r"Tracked 2 of 4 frames.*; stopped at an error: cannot read the mask"):
        bpy.ops.contour_mocap.track_forward(frame_count=4)
    assert_whole(armature, [start + 1, start + 2], absent=[start + 3, start + 4])
    assert scene.frame_current == start
    broken.write_bytes(good)
    scene.frame_set(start + 2)
    assert bpy.ops.contour_mocap.track_forward(frame_count=2) == {"FINISHED"}
    assert_whole(armature, range(start + 1, start + 5), absent=[start + 5], one_run=False)


def test_track_unexpected_solver_error_keeps_finished_frames(project, monkeypatch):
    import bpy

    tracker = next(iter(SOLVERS.values()))   # the default tracker, the one Track Forward runs
    real, calls = tracker.track_frame, []

    def failing_on_third(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise np.linalg.LinAlgError("Singular matrix")
        return real(*args, **kwargs)

    monkeypatch.setattr(tracker, "track_frame", failing_on_third)
    scene, armature = bpy.context.scene, _armature(bpy)
    start = scene.frame_current
    with pytest.raises(RuntimeError, match="Tracked 2 of 3 frames.*; stopped at an error: LinAlgError"):
        bpy.ops.contour_mocap.track_forward(frame_count=3)
    assert_whole(armature, [start + 1, start + 2], absent=[start + 3])


def test_propagate_error_keeps_both_directions_finished_frames(project):
    import bpy

    scene, armature = bpy.context.scene, _armature(bpy)
    frame = scene.frame_current + 3
    scene.frame_set(frame)
    for bone in armature.pose.bones:                         # the artist keys the pose here
        bone.keyframe_insert("rotation_quaternion" if bone.rotation_mode == "QUATERNION" else "rotation_euler")
    assert frame in tracked_keys.artist_frames(armature)
    _mask_file(bpy, frame + 2).write_bytes(b"")             # forward stops at its second frame
    with pytest.raises(RuntimeError, match="stopped at an error: cannot read the mask"):
        bpy.ops.contour_mocap.propagate_correction(frame_count=2)
    assert_whole(armature, [frame + 1], absent=[frame + 2, frame - 1, frame - 2])


class _TrackDriver(_Reports, _TrackingOperator):
    """Track Forward's own methods, driven as its modal handler drives them (Esc after 2 frames)."""
    frame_count = 4
    solver = "paper"
    _make_runs = CONTOUR_MOCAP_OT_track_forward._make_runs
    _settings = CONTOUR_MOCAP_OT_track_forward._settings
    _pins_of = CONTOUR_MOCAP_OT_track_forward._pins_of
    _run = CONTOUR_MOCAP_OT_track_forward._run
    use_pins = True


def test_track_esc_keeps_finished_frames(project):
    import bpy

    scene, armature = bpy.context.scene, _armature(bpy)
    start = scene.frame_current
    driver = _TrackDriver()
    driver._prepare(bpy.context)
    driver._step()
    driver._step()
    assert driver._finish(bpy.context, stopped=True) == {"FINISHED"}
    assert "Tracked 2 of 4 frames (stopped)" in driver.reports[-1][1]
    assert_whole(armature, [start + 1, start + 2], absent=[start + 3, start + 4])
    assert scene.frame_current == start
