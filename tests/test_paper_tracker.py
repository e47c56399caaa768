"""The paper's tracker on a known motion: the Quaternius Husky walking by its own Walk action (read
from Blender frame by frame, plus a forward travel so x translation has work to do), its
silhouette rasterized through a fixed side-on camera as the subject mask of each frame. Starting
from the true pose on the first frame, the tracker follows the rest; the figures it reaches are
held by generous floors (docs/tracker.md has the measured values)."""

import numpy as np

from conftest import DATA, data_path
from contour_mocap.bench.husky_walk import LOCKED, SHAPE, angle_errors_deg, read_husky_walk, side_on_clip
from contour_mocap.core.metrics import silhouette_iou
from contour_mocap.core.paper_tracker import TrackerSettings, track_sequence
from contour_mocap.core.silhouette import rasterize

FRAMES = 31


def test_rasterizer_covers_pixel_centres_and_unions_overlaps():
    triangle = np.array([[[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]]])
    # centres (i + 0.5, j + 0.5) with i + j + 1 <= 10: 10 + 9 + ... + 1
    assert rasterize(triangle, (20, 20)).sum() == 55
    other = np.array([[[2.0, 2.0], [15.0, 3.0], [4.0, 14.0]]])
    both = rasterize(np.concatenate([triangle, other]), (20, 20))
    assert (both == (rasterize(triangle, (20, 20)) | rasterize(other, (20, 20)))).all()
    assert (rasterize(other, (20, 20), box=(3, 4, 12, 11)) == rasterize(other, (20, 20))[4:11, 3:12]).all()


_CACHE = {}


def _scene(bpy, locked=LOCKED, frames=FRAMES, rest_locked=False):
    """The known Husky walk (bench/husky_walk.py); the rig is read from Blender once."""
    if "husky" not in _CACHE:
        _CACHE["husky"] = read_husky_walk(DATA)
    model, subject, camera, truth, masks = side_on_clip(_CACHE["husky"], frames, locked, rest_locked)
    _CACHE["camera"] = camera
    return model, subject, camera.projection, truth, masks


def _angle_errors(model, subject, truth, results):
    return angle_errors_deg(model, subject, [r.basis for r in results[1:]], truth[1:])


def test_tracks_the_husky_walk(blender):
    model, subject, P, truth, masks = _scene(blender)
    progress = []
    results = track_sequence(model, truth[0], masks, [P] * FRAMES, subject.matrix, TrackerSettings(),
                             progress=lambda i, n: progress.append((i, n)))
    assert progress[-1] == (FRAMES, FRAMES) and len(results) == FRAMES
    angle_error = _angle_errors(model, subject, truth, results)
    iou = np.array([r.fit_score for r in results[1:]])
    held = [silhouette_iou(masks[0], m) for m in masks[1:]]   # not tracking at all
    print(f"\nmean in-plane joint-angle error {angle_error.mean():.2f} deg, silhouette IoU mean {iou.mean():.3f} "
          f"min {iou.min():.3f} (holding the first pose: IoU {np.mean(held):.3f})")
    assert results[0].fit_score == 1.0
    assert iou.mean() > 0.65 and iou.min() > 0.5
    assert iou.mean() > np.mean(held) + 0.1
    assert angle_error.mean() < 22.0
    # locked bones kept their starting rotation exactly
    locked = model.skeleton.locked
    for result in results:
        assert np.array_equal(result.basis[locked, :3, :3], truth[0][locked, :3, :3])


def test_locked_bone_stays_at_rest_rotation_and_run_is_deterministic(blender):
    model, subject, P, truth, masks = _scene(blender, locked=("Torso2",), frames=4, rest_locked=True)
    bone = model.skeleton.names.index("Torso2")
    first = track_sequence(model, truth[0], masks, [P] * 4, subject.matrix, TrackerSettings())
    assert any(r.counts["rotation_steps"] for r in first[1:]), "the tracker should have rotated something"
    for result in first:
        assert np.array_equal(result.basis[bone, :3, :3], np.eye(3))
    again = track_sequence(model, truth[0], masks, [P] * 4, subject.matrix, TrackerSettings())
    for a, b in zip(first, again):
        assert np.array_equal(a.basis, b.basis) and a.fit_score == b.fit_score


def test_rasterized_silhouette_matches_blenders_render(blender, tmp_path):
    """Projection and rasterization against Blender: the Walk's first pose rendered by Workbench
    through the same camera covers the same pixels as the core's silhouette."""
    from contour_mocap.core.camera import blender_lens_and_shift

    bpy = blender
    _, _, _, _, masks = _scene(bpy, frames=1)
    camera = _CACHE["camera"]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(data_path("quaternius_animated_animals", "Husky.glb")))
    armature = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    from contour_mocap.operators import rig_bridge
    action = rig_bridge.play_action(armature, "Walk")
    scene = bpy.context.scene
    scene.frame_set(int(action.frame_range[0]))
    skinned = set(rig_bridge.skinned_meshes(armature))
    for obj in scene.objects:
        obj.hide_render = obj.type == "MESH" and obj not in skinned
    data = bpy.data.cameras.new("Camera")
    data.sensor_width, data.sensor_fit = 36.0, "HORIZONTAL"
    data.lens, data.shift_x, data.shift_y = blender_lens_and_shift(camera.intrinsics, sensor_width=36.0)
    data.clip_end = 1000.0
    view = bpy.data.objects.new("Camera", data)
    scene.collection.objects.link(view)
    import mathutils
    view.matrix_world = mathutils.Matrix([list(row) for row in camera.camera_to_world])
    scene.camera = view
    render = scene.render
    render.engine = "BLENDER_WORKBENCH"
    render.resolution_x, render.resolution_y, render.resolution_percentage = SHAPE[1], SHAPE[0], 100
    render.film_transparent = True
    render.image_settings.file_format = "PNG"
    render.image_settings.color_mode = "RGBA"
    render.filepath = str(tmp_path / "husky.png")
    bpy.ops.render.render(write_still=True)
    image = bpy.data.images.load(str(tmp_path / "husky.png"))
    alpha = np.array(image.pixels[:], dtype=float).reshape(SHAPE[0], SHAPE[1], 4)[::-1, :, 3]
    rendered = alpha > 0.5
    assert rendered.sum() > 20000
    iou = silhouette_iou(rendered, masks[0])
    print(f"\nsilhouette IoU against Blender's render: {iou:.4f}")
    assert iou > 0.98


def test_batched_algorithm_1_decides_as_one_step_at_a_time(blender, monkeypatch):
    """The tracker judges a bone's steps in batched runs and evaluates ahead; the plain loop of
    Algorithm 1 (evaluate, turn one step, evaluate again, undo on failure) must take the same steps."""
    from contour_mocap.core import paper_tracker
    from contour_mocap.core.contour_error import pick_side

    class OneStepAtATime(paper_tracker._FrameFit):
        def rotate_component(self, component, upcoming=()):
            bones = self._order(component)
            for _ in range(self.settings.max_passes):
                rotated = False
                for bone in bones:
                    if self._tried(bone):
                        rotated |= self.one_bone(bone)
                if not rotated:
                    break

        def one_bone(self, bone):
            def row():
                errors = self.evaluate(self.points_of(bone))
                return errors.e[bone].tolist(), errors.ed[bone].tolist(), errors.valid[bone].tolist()

            errors = row()
            side = pick_side(errors[0], errors[1], [a and b for a, b in zip(errors[2], self.previous_rows[2][bone])])
            kept = 0
            while side is not None:
                angle = self._next_angle(bone, errors, side, self._axis_signs([bone], [0.0])[0],
                                         self.total_rotation[bone])
                undo = self.state.rotate(bone, self.axes[:, 2], angle) if angle else None
                if undo is None:
                    break
                after = row()
                judged = self._reduced(errors, after, bone, side, self.settings.previous_weight)
                if judged is None:
                    self.state.restore(undo)
                    break
                side, errors = judged, after
                self.total_rotation[bone] += angle
                self.pose_version += 1
                kept += 1
            self.counts["rotation_steps"] += kept
            if kept:
                self.dirty |= self.model.affected[bone]
            self.dirty[bone] = False
            return kept > 0

    model, subject, P, truth, masks = _scene(blender, frames=4)
    batched = track_sequence(model, truth[0], masks, [P] * 4, subject.matrix, TrackerSettings())
    monkeypatch.setattr(paper_tracker, "_FrameFit", OneStepAtATime)
    plain = track_sequence(model, truth[0], masks, [P] * 4, subject.matrix, TrackerSettings())
    assert sum(r.counts["rotation_steps"] for r in plain[1:]) > 100
    for a, b in zip(batched, plain):
        assert a.counts["rotation_steps"] == b.counts["rotation_steps"]
        assert np.allclose(a.basis, b.basis, atol=1e-9) and a.fit_score == b.fit_score
