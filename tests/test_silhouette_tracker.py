"""The silhouette tracker against the paper's on synthetic clips where the truth is known: the
Husky's Gallop (fast legs) evaluated by Blender, its silhouettes drawn by the core rasterizer,
filmed side-on at 320x180 to keep the paper's tracker (seconds per frame) affordable."""

import os

import numpy as np
import pytest

from contour_mocap.bench.tracker_compare import QUATERNIUS_SUBJECT as SUBJECT
from contour_mocap.bench.tracker_compare import model_masks, side_clip
from contour_mocap.core import paper_tracker, pose_hypotheses, silhouette_tracker
from contour_mocap.core.fit import silhouette_of
from contour_mocap.core.key_smoothing import smooth_poses
from contour_mocap.core.metrics import silhouette_iou
from contour_mocap.core.skeleton import forward_kinematics

from conftest import data_path

WIDTH, HEIGHT = 320, 180


@pytest.fixture(scope="module")
def gallop():
    return side_clip(data_path("quaternius_animated_animals", "Husky.glb"), "Gallop", 6, WIDTH, HEIGHT)


def track(tracker, model, basis, masks, projections, settings=None):
    """Either tracker through the same two entry points; per-frame results and IoUs."""
    options = {} if settings is None else {"settings": settings}
    state = tracker.start_tracking(model, basis, masks[0], projections[0], SUBJECT, **options)
    results, ious = [], []
    for mask, P in zip(masks[1:], projections[1:]):
        result = tracker.track_frame(model, state, mask, P, SUBJECT, **options)
        state = result.state
        world = forward_kinematics(model.skeleton, result.basis, root=model.armature_matrix)
        ious.append(silhouette_iou(silhouette_of(model, world, P, mask.shape), mask))
        results.append(result)
    return results, np.array(ious)


def test_gallop_paper_tracker_drifts_silhouette_tracker_holds(gallop):
    model, bases, projections, masks = gallop
    _, paper = track(paper_tracker, model, bases[0], masks, projections)
    results, ours = track(silhouette_tracker, model, bases[0], masks, projections)
    print("paper IoU", np.round(paper, 3), "silhouette IoU", np.round(ours, 3))
    # measured: paper 0.86 0.66 0.55 0.52 0.50; silhouette 0.91 0.83 0.81 0.85 0.85
    assert paper[-1] < 0.6
    assert ours.min() > 0.72 and ours.mean() > paper.mean() + 0.12
    assert all(0.0 <= r.confidence <= 1.0 for r in results)


def test_swapped_leg_start(gallop):
    model, bases, projections, masks = gallop
    fit = silhouette_tracker._FrameFit(model, masks[0], projections[0], SUBJECT,
                                       silhouette_tracker.SilhouetteTrackerSettings())
    world = fit.world_of(bases[0])
    basis = bases[0]
    for pair in silhouette_tracker.LEG_PAIRS:
        delta = pose_hypotheses.swapped_increment(model, world, fit.freedoms, fit.plane_axes, pair)
        assert np.abs(delta).max() > np.radians(5)        # the start really differs
        basis, world = silhouette_tracker.apply_increment(model, basis, world, fit.freedoms, delta, fit.plane_axes)
    _, paper = track(paper_tracker, model, basis, masks[:4], projections[:4])
    _, ours = track(silhouette_tracker, model, basis, masks[:4], projections[:4])
    print("swapped start: paper IoU", np.round(paper, 3), "silhouette IoU", np.round(ours, 3))
    # measured: paper 0.82 0.70 0.59; silhouette 0.91 0.83 0.73
    assert ours.min() > 0.7
    assert ours.mean() > paper.mean() + 0.05


def test_locked_bones_and_joint_limits_hold(gallop):
    model, bases, projections, masks = gallop
    skeleton = model.skeleton
    locked, limits = skeleton.locked.copy(), skeleton.limits.copy()
    neck = skeleton.index("Neck1")
    leg = skeleton.index("FrontUpperLeg.L")
    try:
        skeleton.locked[neck] = True
        skeleton.limits[leg] = [[-0.05, 0.05]] * 3
        results, _ = track(silhouette_tracker, model, bases[0], masks[:4], projections[:4])
    finally:
        skeleton.locked[:], skeleton.limits[:] = locked, limits
    from contour_mocap.core.rotations import matrix_to_euler
    start = matrix_to_euler(bases[0][leg, :3, :3], skeleton.euler_orders[leg])
    excess_start = np.maximum(np.abs(start) - 0.05, 0)
    for result in results:
        assert np.array_equal(result.basis[neck], bases[0][neck])
        after = matrix_to_euler(result.basis[leg, :3, :3] / np.linalg.norm(result.basis[leg, :3, :3], axis=0),
                                skeleton.euler_orders[leg])
        assert np.all(np.maximum(np.abs(after) - 0.05, 0) <= excess_start + 1e-9)


def test_smoothing_keeps_artist_keys_bit_for_bit(gallop):
    model, bases, _, _ = gallop
    rng = np.random.default_rng(3)
    noisy = np.concatenate([bases, bases[::-1]]).copy()
    noisy[..., :3, 3] += rng.normal(0, 0.01, noisy[..., :3, 3].shape)
    fixed = np.zeros(len(noisy), bool)
    fixed[[0, 4, 5, 11]] = True
    smoothed = smooth_poses(noisy, fixed, sigma=1.5)
    assert smoothed[fixed].tobytes() == noisy[fixed].tobytes()
    free = ~fixed
    assert not np.array_equal(smoothed[free], noisy[free])
    rough = np.abs(np.diff(noisy[..., :3, 3], 2, axis=0)).mean()
    assert np.abs(np.diff(smoothed[..., :3, 3], 2, axis=0)).mean() < 0.7 * rough
    rotations = smoothed[free, :, :3, :3] / np.linalg.norm(smoothed[free, :, :3, :3], axis=-2)[..., None, :]
    assert np.allclose(rotations @ np.swapaxes(rotations, -1, -2), np.eye(3), atol=1e-6)


def test_both_trackers_through_track_run_and_a_wrong_mask_is_flagged(gallop):
    from contour_mocap.core.track_run import TrackRun

    model, bases, projections, masks = gallop
    wrong = np.zeros_like(masks[0])
    wrong[20:60, 200:300] = True            # a box away from the animal: no pose explains it
    frame_masks = {0: masks[0], 1: masks[1], 2: masks[2], 3: wrong}
    scores = {}
    for solver in ("paper", "silhouette"):
        run = TrackRun(model, 0, bases[0], [1, 2, 3], frame_masks.__getitem__, lambda f: projections[f], SUBJECT,
                       solver=solver)
        done = run.run()
        assert [t.frame for t in done] == [1, 2, 3]
        scores[solver] = [t.fit_score for t in done]
        if solver == "silhouette":
            assert 3 in run.flagged() and 1 not in run.flagged()
            assert done[-1].doubtful
    assert min(scores["silhouette"][:2]) > 0.8


def test_a_model_out_of_the_frame_is_flagged_and_the_run_goes_on(gallop):
    """A frame whose projection puts the whole model outside the image (a camera solve that
    jumps there, or a model that followed the subject out): both trackers flag it and go on.
    The silhouette tracker failed on it (DAVIS dog-agility, one segmentation seed: a beam
    branch that left the frame) with a reshape error; a branch out of view must not take over."""
    from contour_mocap.core.track_run import TrackRun

    model, bases, projections, masks = gallop
    away = np.array([[1.0, 0.0, -4.0 * WIDTH], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    frame_projections = {0: projections[0], 1: projections[1], 2: away @ np.asarray(projections[2]),
                         3: projections[3]}
    for solver in ("paper", "silhouette"):
        run = TrackRun(model, 0, bases[0], [1, 2, 3], masks.__getitem__, frame_projections.__getitem__, SUBJECT,
                       solver=solver)
        done = run.run()
        assert [t.frame for t in done] == [1, 2, 3]
        assert done[1].fit_score == 0.0 and 2 in run.flagged()
        assert all(np.isfinite(t.basis).all() for t in done)
        run.relabel()           # reads the frame out of view as offering no other labelling
    # a beam branch out of view is tracked alongside without taking over
    state = silhouette_tracker.track_frame(model, silhouette_tracker.start_tracking(
        model, bases[0], masks[0], projections[0], SUBJECT), masks[1], projections[1], SUBJECT).state
    result = silhouette_tracker.track_frame(model, state, masks[2], frame_projections[2], SUBJECT)
    assert result.flagged and not np.isfinite(result.cost) and not result.velocity.any()
    assert result.alternatives == (None,) * len(silhouette_tracker.LEG_PAIRS)
    branched = silhouette_tracker.SilhouetteState(state.basis, state.velocity, state.side_on,
                                                  (result.state, 0.0, 0.0, 0))
    kept = silhouette_tracker.track_frame(model, branched, masks[2], projections[2], SUBJECT)
    print("frame 2 with the branch out of view: IoU", kept.fit_score)
    assert not kept.switched and kept.fit_score > 0.8      # measured 0.885


def test_jacobian_matches_finite_differences(gallop):
    from contour_mocap.core.joint_increment import apply_increment, point_jacobian
    from contour_mocap.core.silhouette import project

    model, bases, projections, masks = gallop
    settings = silhouette_tracker.SilhouetteTrackerSettings(root_yaw=True, root_depth=True, leg_abduction=True)
    fit = silhouette_tracker._FrameFit(model, masks[1], projections[1], SUBJECT, settings)
    # the whole-body turns in and out of the plane and the depth all get a column checked
    fit.freedoms = silhouette_tracker.Freedoms(fit.freedoms.bones, fit.freedoms.axes, True, True, True, True)
    world = fit.world_of(bases[1])
    vertices = np.arange(0, len(model.rest_vertices), 11)
    joints, coefficients = model.skin.joints[vertices], model.weights[vertices]

    def skinned(w):
        skin = (w @ model.inverse_rest)[joints]
        return (np.einsum("nmij,nj->nmi", skin[..., :3, :3], model.rest_vertices[vertices]) + skin[..., :3, 3]) \
            * coefficients[..., None]

    jacobian = point_jacobian(model, world, fit.freedoms, fit.plane_axes, skinned(world), joints, coefficients, fit.P)
    here = project(fit.P, skinned(world).sum(axis=1))[0]
    for column in range(fit.freedoms.size):
        delta = np.zeros(fit.freedoms.size)
        delta[column] = 1e-6
        _, moved = apply_increment(model, bases[1], world, fit.freedoms, delta, fit.plane_axes)
        numeric = (project(fit.P, skinned(moved).sum(axis=1))[0] - here) / 1e-6
        assert np.abs(numeric - jacobian[:, :, column]).max() <= 1e-3 * max(1.0, np.abs(numeric).max())


def test_optional_freedoms_and_untracked_tail(gallop):
    model, bases, projections, masks = gallop
    tail = model.components == 6
    settings = silhouette_tracker.SilhouetteTrackerSettings(root_yaw=True, leg_abduction=True, track_tail=False)
    results, ious = track(silhouette_tracker, model, bases[0], masks[:3], projections[:3], settings)
    assert ious.min() > 0.8
    for result in results:
        assert np.array_equal(result.basis[tail], bases[0][tail])


def _swapped_start(gallop):
    """The frame-0 fit that swaps, the gallop's first pose with both leg pairs swapped, and each
    leg's lowest bone (its paw)."""
    model, bases, projections, masks = gallop
    fit = silhouette_tracker._FrameFit(model, masks[0], projections[0], SUBJECT,
                                       silhouette_tracker.SilhouetteTrackerSettings())
    basis, world = bases[0], fit.world_of(bases[0])
    for pair in silhouette_tracker.LEG_PAIRS:
        delta = pose_hypotheses.swapped_increment(model, world, fit.freedoms, fit.plane_axes, pair)
        basis, world = silhouette_tracker.apply_increment(model, basis, world, fit.freedoms, delta, fit.plane_axes)
    paws = [int(max(np.flatnonzero(model.components == c), key=lambda b: model.depth[b])) for c in (2, 3, 4, 5)]
    return fit, basis, paws


def test_joint_pins_pull_bone_ends_onto_their_markers(gallop):
    """Pins (the artist's clip tracks named after bones) on every frame: from a start with both
    leg pairs swapped, the pinned paws land on the markers; without pins they stay off."""
    from contour_mocap.core.fit import Pin, joints_of
    from contour_mocap.core.track_run import TrackRun

    model, bases, projections, masks = gallop
    fit, basis, paws = _swapped_start(gallop)

    def truth(frame):
        heads, _ = joints_of(model, fit.world_of(bases[frame]), projections[frame])
        return heads[paws]

    def pins_of(frame):
        return [Pin(bone, "head", x, y) for bone, (x, y) in zip(paws, truth(frame))]

    errors = {}
    for pinned in (False, True):
        run = TrackRun(model, 0, basis, [1, 2, 3], masks.__getitem__, projections.__getitem__, SUBJECT,
                       pins_of=pins_of if pinned else None)
        done = run.run()
        errors[pinned] = np.array([np.linalg.norm(joints_of(model, fit.world_of(t.basis), projections[t.frame])[0][paws]
                                                  - truth(t.frame), axis=1).mean() for t in done])
    print("paw error (px) without pins", np.round(errors[False], 2), "with pins", np.round(errors[True], 2))
    assert errors[True].max() < 3.0
    assert errors[True].mean() < 0.5 * errors[False].mean()


def test_a_correction_by_pins_is_not_carried_on_as_motion(gallop):
    """Both leg pairs start swapped and the artist pins the paws on frame 1 only: the pins put
    them right there, and the jump they made is a correction of a wrong pose, not the animal's
    motion, so frame 1 hands on no velocity (carried on, it overshot the next frames: the Fox
    Walk's PCK@0.1 fell with two corrected frames, bench.corrections), and offers no other leg
    labelling to the run's relabelling. Pins that go on from frame to frame (a clip track on a
    paw) are motion and carry it."""
    from contour_mocap.core.fit import Pin, joints_of

    model, bases, projections, masks = gallop
    fit, basis, paws = _swapped_start(gallop)

    def truth(frame):
        return joints_of(model, fit.world_of(bases[frame]), projections[frame])[0][paws]

    def pins_of(frames):
        return lambda frame: [Pin(bone, "head", x, y) for bone, (x, y) in zip(paws, truth(frame))] if frame in frames else []

    settings = silhouette_tracker.SilhouetteTrackerSettings()
    state = silhouette_tracker.start_tracking(model, basis, masks[0], projections[0], SUBJECT, settings)
    results = []
    for frame in (1, 2):
        result = silhouette_tracker.track_frame(model, state, masks[frame], projections[frame], SUBJECT, settings,
                                                pins=pins_of({1})(frame))
        results.append(result)
        state = result.state
    pinned = joints_of(model, fit.world_of(results[0].basis), projections[1])[0][paws]
    assert np.linalg.norm(pinned - truth(1), axis=1).max() < 3.0
    assert not results[0].velocity.any() and results[1].velocity.any()
    # the pins decide the legs' labels on their frame: no other labelling for the run's relabelling
    assert results[0].alternatives == (None, None) and results[1].alternatives != (None, None)

    state = silhouette_tracker.start_tracking(model, bases[0], masks[0], projections[0], SUBJECT, settings)
    for frame in (1, 2):
        result = silhouette_tracker.track_frame(model, state, masks[frame], projections[frame], SUBJECT, settings,
                                                pins=pins_of({1, 2})(frame))
        state = result.state
    assert result.velocity.any()        # frame 2's pins were frame 1's too: its motion is carried


def test_a_leg_folded_into_the_body_is_brought_back_by_its_partner(gallop):
    """A foreleg turned up into the torso has no outline points, so no contour term reaches it:
    without the hidden-leg prior it stays folded; held towards its partner's joint angles it
    comes out where the silhouette's legs are, and the contour fit places it."""
    from contour_mocap.core.components import LEFT_FORELEG
    from contour_mocap.core.fit import joints_of

    model, bases, projections, masks = gallop
    fit = silhouette_tracker._FrameFit(model, masks[1], projections[1], SUBJECT,
                                       silhouette_tracker.SilhouetteTrackerSettings())
    world = fit.world_of(bases[0])
    rows = np.flatnonzero((model.components[fit.freedoms.bones] == LEFT_FORELEG) & (fit.freedoms.axes == 2))
    top = rows[np.argmin(model.depth[fit.freedoms.bones[rows]])]
    delta = np.zeros(fit.freedoms.size)
    delta[top] = np.radians(-120)
    basis, world = silhouette_tracker.apply_increment(model, bases[0], world, fit.freedoms, delta, fit.plane_axes)
    folded = fit.linearize(basis, world)
    assert np.count_nonzero(folded.use_m & (folded.component == LEFT_FORELEG)) < 3     # really hidden
    paw = int(max(np.flatnonzero(model.components == LEFT_FORELEG), key=lambda b: model.depth[b]))
    truth = joints_of(model, fit.world_of(bases[1]), projections[1])[1][paw]
    errors = {}
    for sigma in (0.0, 10.0):
        # the reach test (re-seeding a leg into uncovered subject) left off: this is the prior's case
        settings = silhouette_tracker.SilhouetteTrackerSettings(hidden_leg_deg=sigma, reach_share=0.0)
        result = silhouette_tracker.track_frame(model, silhouette_tracker.SilhouetteState(basis, None), masks[1],
                                                projections[1], SUBJECT, settings)
        errors[sigma] = float(np.linalg.norm(joints_of(model, fit.world_of(result.basis), projections[1])[1][paw]
                                             - truth))
    print("folded foreleg's paw error (px): without the prior", round(errors[0.0], 1), "with", round(errors[10.0], 1))
    # measured: 90.1 without, 14.7 with
    assert errors[10.0] < 25.0 and errors[0.0] > 3 * errors[10.0]


def test_a_leg_left_behind_is_reseeded_into_the_uncovered_subject(gallop):
    """A foreleg turned back by 60 degrees at its shoulder while the subject's leg is where the
    clip has it: the silhouette's leg is left uncovered and the contour terms alone pull the
    model's leg only part of the way (their nearest model points lie on the partner and the
    chest). The reach test turns the leg into the uncovered region and refits it. The body axes
    are off to isolate the reach: with them, frame 3's fit turns the body 8 degrees about the
    vertical to make up for the folded leg, and the reached leg fits no better there (paw 49 px
    off either way)."""
    from contour_mocap.core.components import LEFT_FORELEG
    from contour_mocap.core.fit import joints_of

    model, bases, projections, masks = gallop
    paw = int(max(np.flatnonzero(model.components == LEFT_FORELEG), key=lambda b: model.depth[b]))
    errors = {}
    for frame in (1, 3):
        fit = silhouette_tracker._FrameFit(model, masks[frame], projections[frame], SUBJECT,
                                           silhouette_tracker.SilhouetteTrackerSettings())
        world = fit.world_of(bases[frame - 1])
        rows = np.flatnonzero((model.components[fit.freedoms.bones] == LEFT_FORELEG) & (fit.freedoms.axes == 2))
        delta = np.zeros(fit.freedoms.size)
        delta[rows[np.argmin(model.depth[fit.freedoms.bones[rows]])]] = np.radians(-60)
        basis, _ = silhouette_tracker.apply_increment(model, bases[frame - 1], world, fit.freedoms, delta, fit.plane_axes)
        truth = joints_of(model, fit.world_of(bases[frame]), projections[frame])[1][paw]
        for share in (0.0, 0.01):
            settings = silhouette_tracker.SilhouetteTrackerSettings(reach_share=share, turn_with_body=False)
            result = silhouette_tracker.track_frame(model, silhouette_tracker.SilhouetteState(basis, None),
                                                    masks[frame], projections[frame], SUBJECT, settings)
            assert (result.counts.get("reached", 0) >= 1) == (share > 0)
            errors[frame, share] = float(np.linalg.norm(
                joints_of(model, fit.world_of(result.basis), projections[frame])[1][paw] - truth))
    print("turned-back foreleg's paw error (px) per (frame, reach_share):", {k: round(v, 1) for k, v in errors.items()})
    # measured: frame 1 13.7 without, 3.2 with; frame 3 47.0 without, 2.4 with (1.5 with two refit steps)
    for frame in (1, 3):
        assert errors[frame, 0.01] < 6.0 and errors[frame, 0.0] > 2 * errors[frame, 0.01]


def _moved_clip(model, basis, P, steps):
    """Poses of `basis` moved rigidly by the running sum of `steps` (subject x, y, z in metres),
    and their silhouettes through the fixed projection P."""
    rigid = silhouette_tracker.Freedoms(np.zeros(0, np.int64), np.zeros(0, np.int64), True, False, True)
    world = forward_kinematics(model.skeleton, basis, root=model.armature_matrix)
    poses = []
    for k in range(1, len(steps) + 1):
        delta = np.sum(steps[:k], axis=0)
        poses.append(silhouette_tracker.apply_increment(model, basis, world, rigid, delta, SUBJECT[:3, :3])[0])
    poses = np.array(poses)
    return poses, model_masks(model, poses, [P] * len(poses), (HEIGHT, WIDTH))


def test_nearer_farther_follows_an_animal_running_at_the_camera(gallop):
    """The Husky comes 8 % of its distance nearer each frame: with the depth freedom the model
    grows with it, without it the fit falls behind."""
    model, bases, projections, masks = gallop
    camera = -np.linalg.solve(projections[0][:, :3], projections[0][:, 3])
    root = forward_kinematics(model.skeleton, bases[0], root=model.armature_matrix)[model.root_frames[0], :3, 3]
    step = 0.08 * np.linalg.norm(root - camera)
    _, moved = _moved_clip(model, bases[0], projections[0], [(0.0, 0.0, step)] * 4)
    ious = {}
    for depth in (False, True):
        chosen = silhouette_tracker.SilhouetteTrackerSettings(root_depth=depth)
        _, ious[depth] = track(silhouette_tracker, model, bases[0], [masks[0], *moved], [projections[0]] * 5, chosen)
    print("approaching: IoU without depth", np.round(ious[False], 3), "with", np.round(ious[True], 3))
    assert ious[True].min() > 0.85
    assert ious[True][-1] > ious[False][-1] + 0.05


def test_registration_catches_a_subject_that_jumps_between_frames(gallop):
    """The whole Husky moves a third of its length along its path every frame (a fast dog, or
    footage panned after it): the whole-body shift before the fit keeps up, the local fit alone
    does not."""
    model, bases, projections, masks = gallop
    length = np.ptp(model.rest_vertices, axis=0).max()
    _, moved = _moved_clip(model, bases[0], projections[0], [(length / 3, 0.0, 0.0)] * 3)
    ious = {}
    for radius in (0.0, 40.0):
        chosen = silhouette_tracker.SilhouetteTrackerSettings(register_px=radius)
        _, ious[radius] = track(silhouette_tracker, model, bases[0], [masks[0], *moved], [projections[0]] * 4, chosen)
    print("jumping: IoU without registration", np.round(ious[0.0], 3), "with", np.round(ious[40.0], 3))
    assert ious[40.0].min() > 0.85
    assert ious[40.0].mean() > ious[0.0].mean() + 0.1


def test_one_facing_covers_a_closed_meshs_silhouette(gallop):
    """The Husky's mesh is closed and consistently wound, so the rasterizer draws one facing
    only: the silhouettes of the Gallop frames are the same pixels as with every triangle."""
    from contour_mocap.core.silhouette import covering_triangles, project, rasterize
    from contour_mocap.core.skinning import linear_blend_skinning

    model, bases, projections, _ = gallop
    assert model.closed
    for basis, P in zip(bases, projections):
        world = forward_kinematics(model.skeleton, basis, root=model.armature_matrix)
        vertices = linear_blend_skinning(model.rest_vertices, model.skin, world @ model.inverse_rest,
                                         model.skeleton.deform)
        triangles = project(P, vertices)[0][model.triangles]
        drawn = covering_triangles(triangles, True)
        assert len(drawn) <= len(triangles) // 2 + 1
        assert np.array_equal(rasterize(drawn, (HEIGHT, WIDTH)), rasterize(triangles, (HEIGHT, WIDTH)))


def test_legs_swing_in_the_body_plane_of_an_animal_turning_towards_the_camera(gallop):
    """The Husky gallops while turning 15 degrees a frame towards the camera: its legs swing in
    its own sagittal plane, which turns with it. Turning the bones about the body's axes keeps
    the tracked legs' angle to that plane where the truth has it; turning them about the
    Subject Plane's normal swings them sideways out of it."""
    model, bases, projections, _ = gallop
    yaw = silhouette_tracker.Freedoms(np.zeros(0, np.int64), np.zeros(0, np.int64), False, True)
    turned = np.array([silhouette_tracker.apply_increment(
        model, basis, forward_kinematics(model.skeleton, basis, root=model.armature_matrix), yaw,
        np.array([np.radians(15.0 * k)]), SUBJECT[:3, :3])[0] for k, basis in enumerate(bases)])
    P = projections[0]
    masks = model_masks(model, turned, [P] * len(turned), (HEIGHT, WIDTH))
    legs = np.isin(model.components, [2, 3, 4, 5])
    side_on = silhouette_tracker.root_rotation(model, forward_kinematics(model.skeleton, turned[0], root=model.armature_matrix))

    def out_of_body_plane_deg(basis, truth_world):
        lateral = silhouette_tracker.FreedomAxes.heading(
            SUBJECT[:3, :3], silhouette_tracker.root_rotation(model, truth_world) @ side_on.T).body[:, 2]
        world = forward_kinematics(model.skeleton, basis, root=model.armature_matrix)
        direction = world[legs, :3, 1] / np.linalg.norm(world[legs, :3, 1], axis=1)[:, None]
        return float(np.degrees(np.arcsin(np.abs(direction @ lateral))).mean())

    deviation = {}
    for body in (False, True):
        settings = silhouette_tracker.SilhouetteTrackerSettings(turn_with_body=body)
        results, _ = track(silhouette_tracker, model, turned[0], masks, [P] * len(masks), settings)
        deviation[body] = []
        for result, truth in zip(results, turned[1:]):
            truth_world = forward_kinematics(model.skeleton, truth, root=model.armature_matrix)
            deviation[body].append(abs(out_of_body_plane_deg(result.basis, truth_world)
                                       - out_of_body_plane_deg(truth, truth_world)))
    print("legs' angle to the body plane, off the truth's (deg): plane axes", np.round(deviation[False], 1),
          "body axes", np.round(deviation[True], 1))
    # measured: plane axes 0.9 4.7 3.3 7.2 1.1, body axes 1.1 0.4 0.2 0.6 0.7 (its first frame lags the turn)
    assert max(deviation[True]) < 2.0
    assert max(deviation[False]) > 2 * max(deviation[True]) + 2.0


def test_a_model_facing_away_from_the_animal_is_turned_round(gallop):
    """The Husky turned round between two frames (as an animal does through an end-on view,
    where the silhouette cannot tell which way it turns on): the half-turn hypothesis finds it
    facing its new way; without it the model stays facing the old way, head on the rump."""
    model, bases, projections, _ = gallop
    yaw = silhouette_tracker.Freedoms(np.zeros(0, np.int64), np.zeros(0, np.int64), False, True)
    turned = np.array([silhouette_tracker.apply_increment(
        model, basis, forward_kinematics(model.skeleton, basis, root=model.armature_matrix), yaw,
        np.array([np.pi if k else 0.0]), SUBJECT[:3, :3])[0] for k, basis in enumerate(bases[:3])])
    P = projections[0]
    masks = model_masks(model, turned, [P] * len(turned), (HEIGHT, WIDTH))
    ious, turns = {}, {}
    for threshold in (0.0, 0.75):
        settings = silhouette_tracker.SilhouetteTrackerSettings(turn_test_iou=threshold)
        results, ious[threshold] = track(silhouette_tracker, model, turned[0], masks, [P] * len(masks), settings)
        turns[threshold] = [r.counts.get("turned_round", 0) for r in results]
    print("turned round: IoU without the test", np.round(ious[0.0], 3), "with", np.round(ious[0.75], 3), turns[0.75])
    # measured: without 0.50 0.59, with 0.86 0.83 (turned on the first frame)
    assert turns[0.75][0] == 1 and not any(turns[0.0])
    assert ious[0.75].min() > 0.8 and ious[0.0].max() < ious[0.75].min() - 0.1


def test_a_hinge_bends_when_the_plane_is_a_little_off_the_rigs(blender):
    """The default dog's knees and elbows turn about their ASF rz alone. The fit turns bones about
    the Subject Plane's normal, which lies only nearly along a hinge (the body yawed, the plane a
    little off): such a turn also moves the hinge's locked axes, and was refused, so the demo's
    knees never bent (the sit's hind legs stayed upright). Held to its free axis it is taken."""
    from contour_mocap.bench.long_footage import default_dog_model
    from contour_mocap.core.joint_increment import Freedoms, LimitTest, turned_bases
    from contour_mocap.core.pose_state import axis_angle_matrix
    from contour_mocap.core.rotations import matrix_to_euler

    model = default_dog_model()
    skeleton = model.skeleton
    knee, hip = skeleton.index("ltibia"), skeleton.index("lfemur")
    basis = np.tile(np.eye(4), (len(skeleton.names), 1, 1))
    world = forward_kinematics(skeleton, basis, root=model.armature_matrix)
    rig = model.armature_matrix[:3, :3] / np.linalg.norm(model.armature_matrix[:3, :3], axis=0)
    axes = axis_angle_matrix(rig[:, 1], np.radians(10.0))[:3, :3] @ rig     # the plane 10 degrees off
    freedoms = Freedoms(np.array([knee, hip]), np.array([2, 2]), translate=False)
    turned = turned_bases(basis, world, freedoms, np.arange(2), np.array([[-0.6, 0.3]]), axes)[0]
    limits = LimitTest(model, basis)
    assert list(limits.violations(turned, [knee, hip])) == [True, False]
    held = limits.held(turned, [knee, hip])
    assert not limits.violations(held, [knee, hip]).any()
    assert np.array_equal(held[1], turned[1])                 # a bone free about every axis is as turned
    angles = matrix_to_euler(held[0, :3, :3], skeleton.euler_orders[knee])
    free = skeleton.free_axes[knee]
    assert free.sum() == 1 and np.all(angles[~free] == 0.0)
    assert abs(angles[free][0] + 0.6 * np.cos(np.radians(10.0))) < 0.02


def test_the_beam_hands_over_to_the_labelling_that_fits_the_next_frames(gallop):
    """The beam's two tracks from frame 0: the true pose, and the true pose with both leg pairs
    swapped (the labelling a wrong swap test leaves). Whichever the main track holds, the
    swapped one fits the following frames worse, so the beam ends on the true labelling: it
    hands over when the main track holds the swapped one and keeps the true one otherwise.
    Swap tests are off to isolate the beam (they would re-offer the other labelling too)."""
    from contour_mocap.core.components import LEFT_FORELEG, LEFT_HIND_LEG, RIGHT_FORELEG, RIGHT_HIND_LEG
    from contour_mocap.core.fit import joints_of

    model, bases, projections, masks = gallop
    settings = silhouette_tracker.SilhouetteTrackerSettings(swap_test=False, beam_frames=4)
    fit = silhouette_tracker._FrameFit(model, masks[0], projections[0], SUBJECT, settings)
    world = fit.world_of(bases[0])
    swapped, swapped_world = bases[0], world
    for pair in silhouette_tracker.LEG_PAIRS:
        delta = pose_hypotheses.swapped_increment(model, swapped_world, fit.freedoms, fit.plane_axes, pair)
        swapped, swapped_world = silhouette_tracker.apply_increment(model, swapped, swapped_world, fit.freedoms,
                                                                    delta, fit.plane_axes)
    legs = np.flatnonzero(np.isin(model.components, [LEFT_FORELEG, RIGHT_FORELEG, LEFT_HIND_LEG, RIGHT_HIND_LEG]))
    side_on = silhouette_tracker.root_rotation(model, world)
    still = np.zeros(fit.freedoms.size)
    errors, handed = {}, {}
    for name, main, other in (("swapped held", swapped, bases[0]), ("true held", bases[0], swapped)):
        state = silhouette_tracker.SilhouetteState(
            main, still, side_on, (silhouette_tracker.SilhouetteState(other, still, side_on), 0.0, 0.0, 0))
        frame_errors, switched = [], []
        for frame in range(1, 5):
            result = silhouette_tracker.track_frame(model, state, masks[frame], projections[frame], SUBJECT, settings)
            state = result.state
            switched.append(result.switched)
            tracked = joints_of(model, fit.world_of(result.basis), projections[frame])[1][legs]
            truth = joints_of(model, fit.world_of(bases[frame]), projections[frame])[1][legs]
            frame_errors.append(float(np.linalg.norm(tracked - truth, axis=1).mean()))
        errors[name], handed[name] = np.round(frame_errors, 1), switched
    alone = silhouette_tracker.SilhouetteTrackerSettings(swap_test=False, beam_frames=0)
    state, frame_errors = silhouette_tracker.SilhouetteState(swapped, still, side_on), []
    for frame in range(1, 5):
        result = silhouette_tracker.track_frame(model, state, masks[frame], projections[frame], SUBJECT, alone)
        state = result.state
        tracked = joints_of(model, fit.world_of(result.basis), projections[frame])[1][legs]
        truth = joints_of(model, fit.world_of(bases[frame]), projections[frame])[1][legs]
        frame_errors.append(float(np.linalg.norm(tracked - truth, axis=1).mean()))
    errors["swapped, no beam"] = np.round(frame_errors, 1)
    print("mean leg joint error (px) per frame:", errors, "handed over:", handed)
    # measured: swapped held 2.6 5.4 6.6 3.7 (handed over on frame 1), true held the same;
    # the swapped labelling tracked alone 11.8 16.9 23.0 16.6
    assert any(handed["swapped held"]) and not any(handed["true held"])
    assert errors["swapped held"][-1] < 6.0 and errors["true held"][-1] < 6.0
    assert errors["swapped, no beam"][-1] > 2 * errors["swapped held"][-1]


def test_a_leg_reached_into_the_uncovered_subject_is_refitted_far_enough(gallop):
    """Frame 5, a foreleg turned forward by 40 degrees at its shoulder: the reach test turns it
    back into the uncovered region, but a whole-leg turn leaves the elbow and paw bent wrong,
    and two refit steps do not undo that (the hypothesis keeps the paw 29-30 px off); eight
    (`reach_iterations`, the default) do. Body axes and the beam off to isolate the reach."""
    from contour_mocap.core.components import LEFT_FORELEG, RIGHT_FORELEG
    from contour_mocap.core.fit import joints_of

    model, bases, projections, masks = gallop
    frame, errors = 5, {}
    fit = silhouette_tracker._FrameFit(model, masks[frame], projections[frame], SUBJECT,
                                       silhouette_tracker.SilhouetteTrackerSettings())
    world = fit.world_of(bases[frame - 1])
    for leg in (LEFT_FORELEG, RIGHT_FORELEG):
        paw = int(max(np.flatnonzero(model.components == leg), key=lambda b: model.depth[b]))
        rows = np.flatnonzero((model.components[fit.freedoms.bones] == leg) & (fit.freedoms.axes == 2))
        delta = np.zeros(fit.freedoms.size)
        delta[rows[np.argmin(model.depth[fit.freedoms.bones[rows]])]] = np.radians(40)
        basis, _ = silhouette_tracker.apply_increment(model, bases[frame - 1], world, fit.freedoms, delta, fit.plane_axes)
        truth = joints_of(model, fit.world_of(bases[frame]), projections[frame])[1][paw]
        for steps in (2, 8):
            settings = silhouette_tracker.SilhouetteTrackerSettings(reach_iterations=steps, turn_with_body=False,
                                                                    beam_frames=0)
            result = silhouette_tracker.track_frame(model, silhouette_tracker.SilhouetteState(basis, None),
                                                    masks[frame], projections[frame], SUBJECT, settings)
            assert result.counts.get("reached", 0) >= 1
            errors[leg, steps] = float(np.linalg.norm(
                joints_of(model, fit.world_of(result.basis), projections[frame])[1][paw] - truth))
    print("paw error (px) per (leg, reach_iterations):", {k: round(v, 1) for k, v in errors.items()})
    # measured: left foreleg 30.2 with 2 steps, 2.1 with 8; right 29.3 and 2.3
    for leg in (LEFT_FORELEG, RIGHT_FORELEG):
        assert errors[leg, 8] < 5.0 and errors[leg, 2] > 4 * errors[leg, 8]


def test_a_hypothesis_far_behind_is_dropped_and_the_winner_is_not(gallop):
    """Frame 5 from a foreleg turned forward by 40 degrees (as above), and the model turned
    half round: the reach test's hypotheses and the turn test's start far behind the fit or
    catch up. With pruning (`prune_share`), the ones still far behind after `prune_after` steps
    stop there: fewer evaluations, the same pose."""
    from contour_mocap.core.components import LEFT_FORELEG

    model, bases, projections, masks = gallop
    frame = 5
    fit = silhouette_tracker._FrameFit(model, masks[frame], projections[frame], SUBJECT,
                                       silhouette_tracker.SilhouetteTrackerSettings())
    world = fit.world_of(bases[frame - 1])
    rows = np.flatnonzero((model.components[fit.freedoms.bones] == LEFT_FORELEG) & (fit.freedoms.axes == 2))
    delta = np.zeros(fit.freedoms.size)
    delta[rows[np.argmin(model.depth[fit.freedoms.bones[rows]])]] = np.radians(40)
    basis, _ = silhouette_tracker.apply_increment(model, bases[frame - 1], world, fit.freedoms, delta, fit.plane_axes)
    results = {}
    for share in (0.0, 0.25):
        settings = silhouette_tracker.SilhouetteTrackerSettings(prune_share=share, turn_test_iou=1.0, beam_frames=0)
        results[share] = silhouette_tracker.track_frame(model, silhouette_tracker.SilhouetteState(basis, None),
                                                        masks[frame], projections[frame], SUBJECT, settings)
    counts = {share: result.counts for share, result in results.items()}
    print("counts without / with pruning:", counts[0.0], counts[0.25])
    assert counts[0.0].get("pruned", 0) == 0 and counts[0.25].get("pruned", 0) >= 1
    assert counts[0.25]["evaluations"] < counts[0.0]["evaluations"]
    assert counts[0.25].get("reached", 0) == counts[0.0].get("reached", 0) >= 1
    assert np.abs(results[0.25].basis - results[0.0].basis).max() < 1e-9


def test_the_other_labelling_is_built_where_the_image_shows_the_partner(gallop):
    """A leg pair's other labelling for the run's relabelling: each leg turned in its own plane
    so that its bones' tails land where the partner's are seen lands them within 2.3 working px
    (1.7 on average) on the Husky's gallop; exchanging the joint angles lands them 3.4 px off on
    average, up to 5.1 (the legs hang from either side of the body, one nearer the camera)."""
    from contour_mocap.core.joint_increment import LimitTest
    from contour_mocap.core.silhouette import project

    model, truth, projections, masks = gallop
    settings = silhouette_tracker.SilhouetteTrackerSettings()
    errors = {"image": [], "angles": []}
    for basis, P, mask in zip(truth, projections, masks):
        fit = silhouette_tracker._FrameFit(model, mask, P, SUBJECT, settings)
        world = fit.world_of(basis)

        def tails(w, bones):
            return project(fit.P, w[bones, :3, 3] + w[bones, :3, 1] * model.skeleton.lengths[bones, None])[0]

        for pair in silhouette_tracker.LEG_PAIRS:
            bones = np.flatnonzero(np.isin(model.components, pair) & (model.skeleton.mirror >= 0))
            for way, delta in (("image", pose_hypotheses.exchanged_in_image(fit, world, pair)),
                               ("angles", pose_hypotheses.swapped_increment(model, world, fit.freedoms,
                                                                            fit.axes_at(world), pair))):
                _, moved, _ = fit.step_with_limits(basis, world, delta, LimitTest(model, basis))
                off = np.linalg.norm(tails(moved, bones) - tails(world, model.skeleton.mirror[bones]), axis=1)
                errors[way].append(off.mean())
    assert max(errors["image"]) < 3.0, errors
    assert np.mean(errors["image"]) < 0.6 * np.mean(errors["angles"]), errors


def test_limit_test_reads_every_rotation_order_as_its_own():
    """The default dog's bones have four Euler orders and LimitTest converts them all as 'XYZ'
    with each bone's axes permuted into its order: its angles must be each order's own
    (rotations.matrix_to_euler bone by bone), bit for bit, and a hinge held by it must keep its
    free angle and put back its locked ones."""
    from pathlib import Path
    from types import SimpleNamespace

    from contour_mocap.core.asf import read_asf
    from contour_mocap.core.asf_rig import asf_rig
    from contour_mocap.core.joint_increment import LimitTest
    from contour_mocap.core.rotations import euler_to_matrix, matrix_to_euler

    skeleton = asf_rig(read_asf(Path(__file__).resolve().parents[1] / "assets" / "default_dog" /
                                "default_dog.asf")).skeleton
    orders = skeleton.euler_orders
    assert len(set(orders)) >= 3
    rng = np.random.default_rng(7)
    angles = rng.uniform(-1.2, 1.2, (len(orders), 3))
    bases = np.tile(np.eye(4), (len(orders), 1, 1))
    bases[:, :3, :3] = [euler_to_matrix(a, order) for a, order in zip(angles, orders)]
    limits = LimitTest(SimpleNamespace(skeleton=skeleton), bases)
    unit = bases[:, :3, :3] / np.linalg.norm(bases[:, :3, :3], axis=-2, keepdims=True)   # as LimitTest takes them
    for bone in np.flatnonzero(limits.checked):
        assert np.array_equal(limits.start[bone], matrix_to_euler(unit[bone], orders[bone]))
    hinges = np.flatnonzero(limits.checked & ~skeleton.free_axes.all(axis=1) & skeleton.free_axes.any(axis=1))
    assert len(hinges) >= 4
    turned = bases[hinges].copy()
    turned[:, :3, :3] = [euler_to_matrix(a + 0.1, orders[b]) for a, b in zip(angles[hinges], hinges)]
    held = limits.held(turned, hinges)
    for row, bone in enumerate(hinges):
        after = matrix_to_euler(held[row, :3, :3], orders[bone])
        free = skeleton.free_axes[bone]
        assert np.allclose(after[free], angles[bone][free] + 0.1, atol=1e-12)
        assert np.allclose(after[~free], angles[bone][~free], atol=1e-12)


def test_the_replay_recorder_takes_a_two_process_run_and_replays_it(gallop):
    """bench.tracker_replay's recorder wraps track_frame as TrackRun calls it (with the second
    process's `helper` from the second frame on), and each recorded call replays to its pose."""
    from contour_mocap.bench.tracker_replay import recorder
    from contour_mocap.core.track_run import TrackRun

    model, bases, projections, masks = gallop
    calls = []
    original = silhouette_tracker.track_frame
    silhouette_tracker.track_frame = recorder(original, calls)
    try:
        run = TrackRun(model, 0, bases[0], [1, 2, 3], masks.__getitem__, projections.__getitem__, SUBJECT)
        done = run.run()
        two_processes = run.helper is not None
        run.close()
    finally:
        silhouette_tracker.track_frame = original
    assert two_processes or os.cpu_count() < 2
    assert len(calls) == 3 and all(call["model"] is model for call in calls)
    for call, tracked in zip(calls, done):
        assert np.array_equal(call["basis"], tracked.basis)
        replayed = original(model, call["previous"], call["mask"], call["P"], call["subject_frame"],
                            call["settings"], None, call["pins"])
        assert np.abs(replayed.basis - call["basis"]).max() < 1e-9
