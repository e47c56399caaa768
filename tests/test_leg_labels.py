"""Leg labels decided over a whole run (core.leg_labels): the labelling whose legs swing through
each other wins over one that bounces at the crossings, on swinging legs and on the Husky's Walk
(evaluated by Blender, silhouettes drawn by the core rasterizer) where a stretch of frames was
given the wrong labelling, as a tracker leaves it after a crossing."""

import numpy as np
import pytest

from contour_mocap.bench.tracker_compare import QUATERNIUS_SUBJECT as SUBJECT
from contour_mocap.bench.tracker_compare import side_clip
from contour_mocap.core import leg_labels, pose_hypotheses, silhouette_tracker
from contour_mocap.core.components import LEFT_HIND_LEG, RIGHT_HIND_LEG
from contour_mocap.core.fit import joints_of
from contour_mocap.core.skeleton import forward_kinematics
from contour_mocap.core.track_run import TrackRun

from conftest import data_path

WIDTH, HEIGHT = 320, 180


def swinging_pair(count, period=12.0):
    """(count, 4, 2) two two-joint legs swinging in antiphase about fixed tops (a walk); they
    cross half-way between frames 5 and 6, 11 and 12, ..."""
    t = np.arange(count) + 0.5
    offsets = []
    for phase in (0.0, np.pi):
        angle = 0.5 * np.sin(2 * np.pi * t / period + phase)
        knee = np.stack([np.sin(angle), np.cos(angle)], axis=1)
        paw = knee + np.stack([np.sin(1.3 * angle), np.cos(1.3 * angle)], axis=1)
        offsets.append(np.stack([knee, paw], axis=1))
    return np.concatenate(offsets, axis=1)


def exchanged(offsets):
    return np.concatenate([offsets[:, 2:], offsets[:, :2]], axis=1)


def test_the_labelling_that_bounces_at_the_crossings_is_exchanged_back():
    defaults = silhouette_tracker.SilhouetteTrackerSettings()
    weights = defaults.relabel_data_weight, defaults.relabel_switch_cost, defaults.relabel_largest
    truth = swinging_pair(30)
    wrong = np.zeros(30, bool)
    wrong[6:12] = True                 # a whole swing bounced at two crossings
    tracked = np.where(wrong[:, None, None], exchanged(truth), truth)
    other = exchanged(tracked)
    chosen = leg_labels.choose_labellings(tracked, other, np.zeros(30), *weights)
    assert np.array_equal(chosen, wrong)
    # an other labelling that fits the silhouette clearly worse is not taken, smooth or not
    assert not leg_labels.choose_labellings(tracked, other, np.full(30, 1.0), *weights).any()
    # frames without another labelling keep theirs, and the anchor always does
    none = np.full(30, np.inf)
    assert not leg_labels.choose_labellings(tracked, other, none, *weights).any()
    tracked[0], other[0] = other[0], tracked[0]
    assert not leg_labels.choose_labellings(tracked, other, np.zeros(30), *weights)[0]


@pytest.fixture(scope="module")
def walk():
    return side_clip(data_path("quaternius_animated_animals", "Husky.glb"), "Walk", 24, WIDTH, HEIGHT)


def hind_errors(model, bases, truth, projections):
    """Mean image distance (px) of the hind legs' bone ends from the truth, per frame."""
    legs = np.isin(model.components, [LEFT_HIND_LEG, RIGHT_HIND_LEG])
    legs = np.concatenate([legs, legs])          # heads, then tails
    errors = []
    for basis, true, P in zip(bases, truth, projections):
        ends = [np.concatenate(joints_of(model, forward_kinematics(model.skeleton, b, root=model.armature_matrix), P))
                for b in (basis, true)]
        errors.append(float(np.linalg.norm(ends[0][legs] - ends[1][legs], axis=1).mean()))
    return np.array(errors)


def crossings(model, bases, projections):
    """Frames where the hind paws pass each other along the image x axis."""
    paws = []
    for basis, P in zip(bases, projections):
        tails = joints_of(model, forward_kinematics(model.skeleton, basis, root=model.armature_matrix), P)[1]
        ends = [tails[np.flatnonzero(model.components == leg)[np.argmax(model.depth[model.components == leg])]]
                for leg in (LEFT_HIND_LEG, RIGHT_HIND_LEG)]
        paws.append(ends[0][0] - ends[1][0])
    return np.flatnonzero(np.diff(np.sign(paws)) != 0) + 1


def test_a_stretch_left_with_the_hind_legs_exchanged_is_relabelled(walk):
    model, truth, projections, masks = walk
    settings = silhouette_tracker.SilhouetteTrackerSettings()
    cross = crossings(model, truth, projections)
    assert len(cross) >= 2 and cross[1] < len(truth) - 2, cross
    start, stop = cross[0], cross[1]             # between two crossings: a whole swing
    # the tracked poses: the truth, with the hind legs' labels exchanged from one crossing to the
    # next as a tracker leaves them: the legs where the image shows the truth's, each under the
    # other's name
    tracked = truth.copy()
    pair = silhouette_tracker.LEG_PAIRS[1]
    for f in range(start, stop):
        fit = silhouette_tracker._FrameFit(model, masks[f], projections[f], SUBJECT, settings)
        world = fit.world_of(truth[f])
        delta = pose_hypotheses.exchanged_in_image(fit, world, pair)
        tracked[f] = silhouette_tracker.apply_increment(model, truth[f], world, fit.freedoms, delta, fit.axes_at(world))[0]
    alternatives = []
    for f in range(1, len(truth)):
        fit = silhouette_tracker._FrameFit(model, masks[f], projections[f], SUBJECT, settings)
        cost = fit.linearize(tracked[f], fit.world_of(tracked[f])).cost
        alternatives.append(silhouette_tracker.other_labellings(model, tracked[f], cost, masks[f], projections[f],
                                                                SUBJECT, settings))
    bases, changed = leg_labels.relabelled(model, truth[0], projections[0], tracked[1:], alternatives, projections[1:],
                                           silhouette_tracker.LEG_PAIRS, settings.relabel_data_weight,
                                           settings.relabel_switch_cost, settings.relabel_largest)
    before = hind_errors(model, tracked[1:], truth[1:], projections[1:])
    after = hind_errors(model, bases, truth[1:], projections[1:])
    stretch = np.arange(start, stop) - 1
    print("crossings", cross, "changed", np.flatnonzero(changed) + 1)
    print("hind leg error before", np.round(before, 1), "after", np.round(after, 1))
    assert changed[stretch].all()
    assert after[stretch].max() < 0.5 * before[stretch].min()
    assert after.mean() < 0.5 * before.mean()
    # the other labelling built by exchanging the joint angles instead lands the legs off where
    # the image shows them, fits worse than the wrong labels, and leaves the stretch as it is
    by_angles = [tuple(None if o is None else o._replace(in_image=o.by_angles) for o in options)
                 for options in alternatives]
    _, unchanged = leg_labels.relabelled(model, truth[0], projections[0], tracked[1:], by_angles, projections[1:],
                                         silhouette_tracker.LEG_PAIRS, settings.relabel_data_weight,
                                         settings.relabel_switch_cost, settings.relabel_largest)
    assert not unchanged[stretch].any()


def test_a_track_run_relabels_once_and_keeps_the_start(walk):
    model, truth, projections, masks = walk
    run = TrackRun(model, 0, truth[0], range(1, 8), lambda f: masks[f], lambda f: projections[f], SUBJECT)
    run.run()
    assert all(t.alternatives is not None for t in run.done)
    before = [t.basis.copy() for t in run.done]
    changed = run.relabel()
    assert set(changed) <= set(range(1, 8))
    for t, basis in zip(run.done, before):
        assert (t.frame in changed) != np.array_equal(t.basis, basis)
        assert t.alternatives is None
    assert run.relabel() == []
    paper = TrackRun(model, 0, truth[0], range(1, 3), lambda f: masks[f], lambda f: projections[f], SUBJECT,
                     solver="paper")
    paper.run()
    assert paper.relabel() == []


def two_pairs(count, period=24.0, lag=4, jitter=0.0):
    """(fore, hind) offsets of two swinging pairs in a walk: the fore pair's swing follows the
    hind pair's `lag` frames later; `jitter`: noise of a tracker's legs frame to frame."""
    hind = swinging_pair(count + lag, period)
    rng = np.random.default_rng(7)
    return [legs + rng.normal(0.0, jitter, legs.shape) for legs in (hind[:count], hind[lag:])]


def test_the_gait_exchanges_back_a_pair_its_silhouette_holds_exchanged():
    """The Shiba Inu's case: the hind pair's labels wrong over a swing where its other labelling
    fits the silhouette a little worse, the legs jittering as tracked. Alone, the pair takes
    back a part of the swing at most; with the fore pair's gait all of it, and the fore pair
    keeps its right labels."""
    defaults = silhouette_tracker.SilhouetteTrackerSettings()
    weights = defaults.relabel_data_weight, defaults.relabel_switch_cost, defaults.relabel_largest
    count = 48
    fore, hind = two_pairs(count, jitter=0.05)
    wrong = np.zeros(count, bool)
    wrong[18:30] = True                  # a whole swing of the hind pair, crossing to crossing
    hind_tracked = np.where(wrong[:, None, None], exchanged(hind), hind)
    hind_extra = np.where(wrong, 0.5, 1.0)
    hind_extra[0] = np.inf
    fore_extra = np.full(count, 1.0)
    fore_extra[0] = np.inf
    series = {0: (fore, exchanged(fore), fore_extra), 1: (hind_tracked, exchanged(hind_tracked), hind_extra)}
    alone = {p: leg_labels.choose_labellings(*series[p], *weights) for p in series}
    assert not alone[0].any() and not np.array_equal(alone[1], wrong)
    headings = np.tile([1.0, 0.0], (count, 1))
    together = leg_labels.with_gait(series, headings, alone, weights, defaults.relabel_gait_weight)
    assert not together[0].any()
    assert np.array_equal(together[1], wrong)
    # without a gait the pass changes nothing: pairs unrelated (one still), or a run too short
    still = {0: (np.repeat(fore[:1], count, axis=0), exchanged(np.repeat(fore[:1], count, axis=0)), fore_extra),
             1: series[1]}
    assert leg_labels.with_gait(still, headings, alone, weights, defaults.relabel_gait_weight) is alone
    short = {p: tuple(part[:leg_labels.GAIT_FRAMES] for part in series[p]) for p in series}
    short_alone = {p: pick[:leg_labels.GAIT_FRAMES] for p, pick in alone.items()}
    assert leg_labels.with_gait(short, headings[:leg_labels.GAIT_FRAMES], short_alone, weights,
                                defaults.relabel_gait_weight) is short_alone
    # frames seen end-on carry no swing: none seen, no gait
    assert leg_labels.with_gait(series, np.full((count, 2), np.nan), alone, weights,
                                defaults.relabel_gait_weight) is alone


def test_the_gait_relation_of_a_walk():
    """A walk's lag and gain come back from its swings, with a quarter of the hind pair's frames
    exchanged too, and none with half of them; a pace (the pairs in step) has lag 0; a trot's
    pairs swing opposite."""
    fore, hind = two_pairs(48, lag=4)
    heading = np.tile([1.0, 0.0], (48, 1))
    swing_f, swing_h = leg_labels.swing(fore, heading), leg_labels.swing(hind, heading)
    assert leg_labels.stride(swing_h, leg_labels.GAIT_FRAMES) == 24
    lag, gain = leg_labels.gait_relation(swing_f, swing_h)
    assert lag == -4 and gain == pytest.approx(1.0, abs=0.05)     # fore[t] = hind[t - 4]
    exchanged_h = swing_h.copy()
    exchanged_h[18:30] *= -1
    lag, gain = leg_labels.gait_relation(swing_f, exchanged_h)
    assert lag == -4 and gain == pytest.approx(1.0, abs=0.05)
    mixed = swing_h.copy()
    mixed[::2] *= -1                     # every other frame exchanged: no telling the sign
    assert leg_labels.gait_relation(swing_f, mixed) is None
    assert leg_labels.gait_relation(swing_h, swing_h) == (0, pytest.approx(1.0))
    assert leg_labels.gait_relation(swing_h, -swing_h) == (0, pytest.approx(-1.0))


def test_the_husky_walk_shows_its_gait_and_keeps_its_labels():
    """On a rig's walk (evaluated by Blender, 48 frames side-on) the pairs' swings show a gait,
    and with the gait term the right labels stay where each pair's other labelling is offered
    at no extra silhouette cost. With the hind pair's labels exchanged over a swing where the
    silhouette prefers them so (the right labelling offered back at twice the extra data energy
    of the frames around), each pair alone keeps them and the gait takes them back."""
    model, truth, projections, _ = side_clip(data_path("quaternius_animated_animals", "Husky.glb"), "Walk", 48,
                                             WIDTH, HEIGHT)
    settings = silhouette_tracker.SilhouetteTrackerSettings()
    pairs = silhouette_tracker.LEG_PAIRS
    fit = silhouette_tracker._FrameFit(model, np.ones((HEIGHT, WIDTH), bool), projections[0], SUBJECT, settings)

    def exchanged_pose(basis, pair):
        world = fit.world_of(basis)
        delta = pose_hypotheses.swapped_increment(model, world, fit.freedoms, fit.plane_axes, pair)
        return silhouette_tracker.apply_increment(model, basis, world, fit.freedoms, delta, fit.plane_axes)[0]

    def relabel(tracked, extra, gait_weight):
        # both ways of building the other labelling given alike: the test is about the gait
        alternatives = [tuple(silhouette_tracker.OtherLabelling(*[(exchanged_pose(basis, pair), extra[f][p])] * 2)
                              for p, pair in enumerate(pairs))
                        for f, basis in enumerate(tracked[1:], start=1)]
        return leg_labels.relabelled(model, truth[0], projections[0], tracked[1:], alternatives, projections[1:],
                                     pairs, settings.relabel_data_weight, settings.relabel_switch_cost,
                                     settings.relabel_largest, gait_weight)

    worlds = [fit.world_of(basis) for basis in truth]
    headings = np.array([leg_labels.body_heading(model, world, P, pairs)[0] for world, P in zip(worlds, projections)])
    swings = [leg_labels.swing(np.array([leg_labels.leg_offsets(model, world, P, pair)[0]
                                         for world, P in zip(worlds, projections)]), headings) for pair in pairs]
    assert leg_labels.gait_relation(*swings) is not None
    assert not relabel(truth, np.zeros((len(truth), 2)), settings.relabel_gait_weight)[1].any()
    cross = crossings(model, truth, projections)
    start, stop = cross[1], cross[2]
    tracked = truth.copy()
    for f in range(start, stop):
        tracked[f] = exchanged_pose(truth[f], pairs[1])
    # offered at an extra data energy of 3 a frame, 6 over the stretch
    extra = np.full((len(truth), 2), 3.0 / settings.relabel_data_weight)
    extra[start:stop, 1] *= 2.0
    before = hind_errors(model, tracked[1:], truth[1:], projections[1:])
    assert not relabel(tracked, extra, 0.0)[1].any()
    bases, changed = relabel(tracked, extra, settings.relabel_gait_weight)
    after = hind_errors(model, bases, truth[1:], projections[1:])
    print("crossings", cross, "changed", np.flatnonzero(changed) + 1, "hind error", before.mean(), "->", after.mean())
    assert np.array_equal(np.flatnonzero(changed) + 1, np.arange(start, stop))
    assert after.mean() < 0.01 * before.mean()


def test_a_pair_is_decided_on_the_labelling_its_sampling_can_tell():
    """Swinging legs sampled finely (a walk: 0.03-0.06 leg lengths a frame) are decided on the
    other labelling as the image shows it; sampled coarsely (a gallop at its 25 frames/s,
    0.11-0.14, where a swing through a crossing and a bounce back look alike between frames) on
    the one with the joint angles exchanged. Here the two are offered with opposite extra costs,
    so which one was read shows in what changes."""
    slow, fast = swinging_pair(40, 48.0), swinging_pair(40, 8.0)
    assert leg_labels.sampled_finely(slow / np.abs(slow).max())
    assert not leg_labels.sampled_finely(fast / np.abs(fast).max())
    settings = silhouette_tracker.SilhouetteTrackerSettings()
    pairs = silhouette_tracker.LEG_PAIRS
    for action, fine in (("Walk", True), ("Gallop", False)):
        model, truth, projections, masks = side_clip(data_path("quaternius_animated_animals", "Husky.glb"), action,
                                                     16, WIDTH, HEIGHT)
        alternatives = []
        for f in range(1, len(truth)):
            fit = silhouette_tracker._FrameFit(model, masks[f], projections[f], SUBJECT, settings)
            world = fit.world_of(truth[f])
            options = []
            for pair in pairs:
                exchanged = silhouette_tracker.apply_increment(
                    model, truth[f], world, fit.freedoms, pose_hypotheses.exchanged_in_image(fit, world, pair),
                    fit.axes_at(world))[0]
                options.append(silhouette_tracker.OtherLabelling((exchanged, -1.0), (exchanged, 1.0)))
            alternatives.append(tuple(options))
        _, changed = leg_labels.relabelled(model, truth[0], projections[0], truth[1:], alternatives, projections[1:],
                                           pairs, settings.relabel_data_weight, settings.relabel_switch_cost,
                                           settings.relabel_largest)
        assert changed.any() == fine, action
