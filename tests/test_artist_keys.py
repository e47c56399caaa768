"""Keys the artist set by hand survive every operator, bit for bit.

A property-based test (hypothesis, fixed seed, a few examples since each runs the real
operators on the capture project) mixes what an artist does with keys (insert a key on a bone,
edit the value of a tracked key, move a key to another frame) with runs of Track Forward,
Propagate Correction and Segment Subject, and after every run checks each key the artist made:
its frame, value and interpolation exactly as set. operators/tracked_keys.py is what tells the
artist's keys from the tracker's.
"""

import shutil
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, example, given, seed, settings
from hypothesis import strategies as st

from capture_project import capture_template, ensure_registered, open_copy  # noqa: F401 (fixture)
from contour_mocap.operators import tracked_keys

FRAMES = range(1, 13)    # the project's clip frames

ARTIST_STEP = st.one_of(
    st.tuples(st.just("insert"), st.sampled_from(FRAMES), st.integers(0, 10 ** 6), st.floats(-1.0, 1.0)),
    st.tuples(st.just("edit"), st.integers(0, 10 ** 6), st.floats(-1.0, 1.0)),
    st.tuples(st.just("move"), st.integers(0, 10 ** 6), st.sampled_from(FRAMES)),
)
RUN_STEP = st.one_of(
    st.tuples(st.just("track"), st.sampled_from(FRAMES), st.integers(1, 3)),
    st.tuples(st.just("propagate"), st.integers(0, 10 ** 6)),
    st.tuples(st.just("segment"),),
)


def _curves(armature):
    bag = tracked_keys._channelbag(armature)
    return [] if bag is None else sorted((c for c in bag.fcurves if c.data_path.startswith("pose.bones")),
                                         key=lambda c: (c.data_path, c.array_index))


def _key_at(curve, frame):
    return next((k for k in curve.keyframe_points if k.co[0] == frame), None)


def _state(key):
    return (tuple(key.co), key.interpolation, key.handle_left_type, key.handle_right_type)


class Artist:
    """Does what an artist does with keys, and remembers every key it made (curve, frame) -> state."""

    def __init__(self, bpy, armature):
        self.bpy, self.armature, self.made = bpy, armature, {}

    def _remember(self, curve, frame):
        self.made[(curve.data_path, curve.array_index, frame)] = _state(_key_at(curve, frame))

    def insert(self, frame, pick, value):
        bone = self.armature.pose.bones[pick % len(self.armature.pose.bones)]
        path = "rotation_quaternion" if bone.rotation_mode == "QUATERNION" else "rotation_euler"
        index = pick % (4 if path == "rotation_quaternion" else 3)
        self.bpy.context.scene.frame_set(frame)
        getattr(bone, path)[index] = value
        assert bone.keyframe_insert(path, index=index, frame=frame)
        curve = next(c for c in _curves(self.armature) if c.data_path == f'pose.bones["{bone.name}"].{path}'
                     and c.array_index == index)
        self._remember(curve, frame)

    def _tracker_keys(self):
        return [(c, k) for c in _curves(self.armature) for k in c.keyframe_points
                if (c.data_path, c.array_index, k.co[0]) not in self.made]

    def edit(self, pick, value):
        keys = self._tracker_keys()
        if keys:
            curve, key = keys[pick % len(keys)]
            key.co[1] = value
            curve.update()
            self._remember(curve, key.co[0])

    def move(self, pick, frame):
        keys = self._tracker_keys()
        if not keys:
            return
        curve, key = keys[pick % len(keys)]
        if _key_at(curve, frame) is not None:
            return
        shift = frame - key.co[0]
        for point in (key.co, key.handle_left, key.handle_right):
            point[0] += shift
        curve.update()
        self._remember(curve, frame)

    def check(self, after):
        curves = {(c.data_path, c.array_index): c for c in _curves(self.armature)}
        for (path, index, frame), state in self.made.items():
            key = _key_at(curves[(path, index)], frame)
            assert key is not None, f"after {after}: the artist's key {path}[{index}] on frame {frame} is gone"
            assert _state(key) == state, f"after {after}: the artist's key {path}[{index}] on frame {frame} changed"


def _run(bpy, artist, step):
    scene = bpy.context.scene
    if step[0] == "track":
        scene.frame_set(step[1])
        operator, options = bpy.ops.contour_mocap.track_forward, {"frame_count": step[2]}
    elif step[0] == "propagate":
        frames = sorted(tracked_keys.artist_frames(artist.armature))
        if not frames:
            return
        scene.frame_set(frames[step[1] % len(frames)])
        operator, options = bpy.ops.contour_mocap.propagate_correction, {"frame_count": 1}
    else:
        operator, options = bpy.ops.contour_mocap.segment, {}
    try:
        operator(**options)
    except RuntimeError as refused:       # e.g. no frame to track before the next artist key
        assert "Error" in str(refused)


@settings(max_examples=10, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@seed(11)
@example(plan=[([("insert", 4, 7, 0.25), ("edit", 3, 0.5)], ("track", 2, 3)),
               ([("move", 1, 9)], ("propagate", 0)), ([("insert", 6, 2, -0.5)], ("segment",))])
@given(st.lists(st.tuples(st.lists(ARTIST_STEP, min_size=1, max_size=3), RUN_STEP), min_size=1, max_size=3))
def test_artist_keys_survive_tracking_propagation_and_segmentation(capture_template, plan):
    import bpy

    ensure_registered()
    folder = Path(tempfile.mkdtemp(prefix="artist_keys_"))
    try:
        open_copy(capture_template, folder / "project")
        armature = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
        bpy.context.view_layer.objects.active = armature
        bpy.context.scene.frame_set(1)
        bpy.ops.contour_mocap.track_forward(frame_count=2)   # tracked keys for the artist to edit
        artist = Artist(bpy, armature)
        for artist_steps, run in plan:
            for step in artist_steps:
                getattr(artist, step[0])(*step[1:])
            artist.check("the artist's own edits")
            _run(bpy, artist, run)
            artist.check(run)
        assert artist.made or not plan
    finally:
        shutil.rmtree(folder, ignore_errors=True)
