"""Other poses a frame's fit is tested against, each refitted and kept when it fits clearly better.

The silhouette tracker's local fit (core.silhouette_tracker) only reaches poses near where it
starts, and three of its commonest failures start far from the truth: a leg pair tracked with
left and right exchanged after the legs crossed (a side-on silhouette barely tells them apart),
a body that turned back through an end-on view and faces away from the animal, and a leg that
stayed with its partner while the subject's stepped out. Each test here builds that other pose
from the fitted one, refits it through the fit's own solver (`_FrameFit.refit` / `solve`) and
keeps it when its data cost is `swap_margin` lower.
"""

import cv2
import numpy as np

from .components import LEFT_FORELEG, LEFT_HIND_LEG, RIGHT_FORELEG, RIGHT_HIND_LEG
from .joint_increment import FreedomAxes, apply_increment
from .silhouette import project

LEG_PAIRS = ((LEFT_FORELEG, RIGHT_FORELEG), (LEFT_HIND_LEG, RIGHT_HIND_LEG))


def _in_plane_angles(world, lengths, axes):
    direction = world[:, :3, 1] * lengths[:, None]
    local = direction @ axes
    return np.arctan2(local[:, 1], local[:, 0])


def _below_top(model, freedoms, pair, skip):
    """(R,) bool: the freedoms' bones of the pair at least `skip` levels below their leg's top free bone."""
    keep = np.zeros(len(freedoms.bones), bool)
    for leg in pair:
        rows = np.flatnonzero(model.components[freedoms.bones] == leg)
        if len(rows):
            depth = model.depth[freedoms.bones[rows]]
            keep[rows[depth - depth.min() >= skip]] = True
    return keep


def swapped_increment(model, world, freedoms, axes, pair, skip=0):
    """The increment exchanging the in-plane joint angles of a leg pair's mirrored bones (those
    `skip` levels or more below the leg's top: 0 swaps the whole legs)."""
    angles = _in_plane_angles(world, model.skeleton.lengths, FreedomAxes.of(axes).body)
    parents = model.parents
    joint = angles - np.where(parents >= 0, angles[np.maximum(parents, 0)], 0.0)
    mirror = model.skeleton.mirror
    delta = np.zeros(freedoms.size)
    lower = _below_top(model, freedoms, pair, skip)
    for row, (bone, axis) in enumerate(zip(freedoms.bones, freedoms.axes)):
        partner = mirror[bone]
        if axis == 2 and model.components[bone] in pair and partner >= 0 and lower[row]:
            delta[row] = (joint[partner] - joint[bone] + np.pi) % (2 * np.pi) - np.pi
    return delta


def exchanged_in_image(fit, world, pair):
    """The increment giving a leg pair its other labelling as the image shows it: each leg's
    bones turned in its own sagittal plane, top down, so that each bone's tail lands on the
    point of that plane seen where its partner's tail is seen.

    Exchanging the joint angles (`swapped_increment`) gives each leg the other's shape, but
    not the other's place in the image: the two legs stand on either side of the body, one
    nearer the camera, and their tops differ, so the exchanged legs land a few pixels to a few
    dozen (the default dog's hind legs, which hang from the pelvis at different angles) from
    where the partner was seen, and a short refit does not close that: the other labelling
    then scored as fitting the silhouette worse than it does (docs/tracker_beyond.md,
    fourteenth session)."""
    model, freedoms = fit.model, fit.freedoms
    body = FreedomAxes.of(fit.axes_at(world)).body
    lengths, mirror = model.skeleton.lengths, model.skeleton.mirror
    heads = world[:, :3, 3]
    tails = heads + world[:, :3, 1] * lengths[:, None]
    in_plane = {int(b): row for row, (b, a) in enumerate(zip(freedoms.bones, freedoms.axes)) if a == 2}
    delta = np.zeros(freedoms.size)
    for leg in pair:
        bones = np.flatnonzero(model.components == leg)
        bones = bones[np.argsort(model.depth[bones], kind="stable")]
        # each bone end in the body's (x, y): turning a bone about body z moves its subtree within
        # planes of constant z, so the turns compose in 2D
        ends = {int(b): (heads[b] @ body[:, :2], tails[b] @ body[:, :2]) for b in bones}
        for bone in ends:
            row, partner = in_plane.get(bone), int(mirror[bone])
            if row is None or partner < 0:
                continue
            seen = project(fit.P, tails[partner][None])[0][0]
            target = _plane_point(fit, seen, tails[bone], body[:, 2])
            if target is None:
                continue
            head, tail = ends[bone]
            to_target, along = target @ body[:, :2] - head, tail - head
            turn = (np.arctan2(to_target[1], to_target[0]) - np.arctan2(along[1], along[0]) + np.pi) % (2 * np.pi) - np.pi
            delta[row] = turn
            rotation = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
            for child in bones[model.subtree[bone, bones]]:
                ends[int(child)] = tuple(head + rotation @ (point - head) for point in ends[int(child)])
    return delta


def pinned_pair(fit, pair):
    """A pin on either leg of the pair: the artist says which leg is which, so the other labelling
    is worth a refit even where the legs are apart (a pair tracked exchanged, pinned right, is too
    far from its pins for the fit to pass one leg through the other)."""
    return fit.pins is not None and bool(np.isin(fit.model.components[fit.pins[0]], pair).any())


def legs_overlap(fit, world, pair):
    """True when the two legs' projected bones come within `swap_overlap_px` of each other
    (legs meeting at the hips count: re-fitting the other labelling there is cheap insurance)."""
    model = fit.model
    samples = np.linspace(0, 1, 6)
    chains = []
    for component in pair:
        bones = np.flatnonzero(model.components == component)
        if not len(bones):
            return False
        heads = world[bones, :3, 3]
        tails = heads + world[bones, :3, 1] * model.skeleton.lengths[bones, None]
        points = heads[:, None] * (1 - samples[None, :, None]) + tails[:, None] * samples[None, :, None]
        chains.append(project(fit.P, points.reshape(-1, 3))[0])
    offset = chains[0][:, None] - chains[1][None]
    d2 = offset[..., 0] ** 2 + offset[..., 1] ** 2
    return bool(d2.min() <= fit.settings.swap_overlap_px ** 2)


def swap_velocity(model, freedoms, velocity, pair, skip=0):
    velocity = velocity.copy()
    lower = _below_top(model, freedoms, pair, skip)
    index = {(int(b), int(a)): row for row, (b, a) in enumerate(zip(freedoms.bones, freedoms.axes))}
    for row, (bone, axis) in enumerate(zip(freedoms.bones, freedoms.axes)):
        partner = model.skeleton.mirror[bone]
        other = index.get((int(partner), int(axis)))
        if model.components[bone] in pair and other is not None and other > row and lower[row]:
            velocity[row], velocity[other] = velocity[other], velocity[row]
    return velocity


def swap_tests(fit, best, motion):
    """Each leg pair whose legs overlap (or is pinned) refitted from its other labelling: the
    whole legs' joint angles exchanged, then (`swap_lower`) only the bones below each leg's top
    (the legs crossed below it). Returns (best, motion, the pairs swapped, the ambiguity of the
    closest test 0..1, the runner-up (cost gap, basis, motion) within `beam_share` or None)."""
    model, settings = fit.model, fit.settings
    swapped, ambiguity, runner_up = [], 0.0, None
    for pair in LEG_PAIRS:
        if not (legs_overlap(fit, best.world, pair) or pinned_pair(fit, pair)):
            continue
        fit.counts["swap_tests"] += 1
        reference, reference_motion = best, motion
        for skip in (0, 1) if settings.swap_lower else (0,):
            delta = swapped_increment(model, reference.world, fit.freedoms, fit.axes_at(reference.world), pair, skip)
            if not delta.any():
                continue
            other, other_total = fit.refit(reference.basis, reference.world, delta)
            base = max(reference.cost, 1e-12)
            closeness = 1.0 - min(abs(other.cost - reference.cost) / (settings.swap_margin * base), 1.0)
            other_motion = swap_velocity(model, fit.freedoms, reference_motion, pair, skip) + other_total
            if other.cost < best.cost * (1 - settings.swap_margin):
                loser = (best, motion)
                best = fit.with_outline(other)
                motion = other_motion
                swapped = [p for p in swapped if p != pair] + [pair]
            else:
                loser = (other, other_motion)
            gap = loser[0].cost - best.cost
            if settings.beam_frames > 0 and gap <= settings.beam_share * best.cost:
                if runner_up is None or gap < runner_up[0]:
                    runner_up = (gap, loser[0].basis.copy(), loser[1])
            ambiguity = max(ambiguity, closeness)
    return best, motion, swapped, ambiguity, runner_up


def _silhouette_centre(mask, box):
    ys, xs = np.nonzero(mask)
    return np.array([xs.mean() + box[0], ys.mean() + box[1]]) if len(xs) else None


def turned_round(fit, best, motion):
    """(best, motion) after testing the body turned half round about the vertical, moved back
    over its silhouette's centre and refitted: kept when it fits `swap_margin` better. Through
    an end-on view (an animal facing the camera) the silhouette cannot tell which way it goes
    on turning, and a model that turned back faces away from the animal, its head on the rump,
    where no local step reaches."""
    model, settings = fit.model, fit.settings
    half = np.zeros(fit.freedoms.size)
    half[-1] = np.pi                                  # yaw is the last freedom
    basis, world = apply_increment(model, best.basis, best.world, fit.freedoms, half, fit.axes_at(best.world))
    before, after = _silhouette_centre(*fit.model_mask(best.world)), _silhouette_centre(*fit.model_mask(world))
    if before is None or after is None:
        return best, motion
    back = fit.shift_increment(world, before - after)
    basis, world = apply_increment(model, basis, world, fit.freedoms, back, fit.axes_at(world))
    fit.counts["turn_tests"] = fit.counts.get("turn_tests", 0) + 1
    other, total = fit.solve(basis, world, settings.iterations, final_outline=False, rival=best.cost)
    if other.cost < best.cost * (1 - settings.swap_margin):
        fit.counts["turned_round"] = 1
        return fit.with_outline(other), total
    return best, motion


def uncovered_regions(fit, linearization):
    """Centroids (k, 2) working px, largest first, of the subject regions the model's silhouette
    leaves uncovered, thinned by `reach_erode_px` (a fit's slivers along the outline are no
    region) and at least `reach_share` of the subject's area."""
    settings = fit.settings
    covered = np.zeros(fit.field.mask.shape, bool)
    x0, y0, x1, y1 = linearization.box
    covered[y0:y1, x0:x1] = linearization.model_mask
    uncovered = (fit.field.mask & ~covered).astype(np.uint8)
    if settings.reach_erode_px > 0:
        uncovered = cv2.erode(uncovered, np.ones((3, 3), np.uint8), iterations=settings.reach_erode_px)
    count, _, stats, centroids = cv2.connectedComponentsWithStats(uncovered, connectivity=8)
    area = stats[1:, cv2.CC_STAT_AREA].astype(np.float64)
    big = np.flatnonzero(area >= settings.reach_share * fit.field.area)
    return centroids[1:][big[np.argsort(-area[big])]]


def _plane_point(fit, pixel, through, normal):
    """The point seen at `pixel` on the plane through `through` with the unit `normal` (the
    body's sagittal plane; None for a view along the plane)."""
    camera = -np.linalg.solve(fit.P[:, :3], fit.P[:, 3])
    ray = np.linalg.solve(fit.P[:, :3], np.array([pixel[0], pixel[1], 1.0]))
    facing = float(normal @ ray)
    if abs(facing) < 1e-12:
        return None
    return camera + ray * float(normal @ (through - camera)) / facing


def reach_increment(fit, world, leg, pixel):
    """The increment turning leg `leg` about its top free bone's head (the body's z) so that the
    leg's mean bone point points at the point seen at `pixel` in the leg's sagittal plane."""
    model, freedoms = fit.model, fit.freedoms
    rows = np.flatnonzero((model.components[freedoms.bones] == leg) & (freedoms.axes == 2))
    delta = np.zeros(freedoms.size)
    if not len(rows):
        return delta
    top = rows[np.argmin(model.depth[freedoms.bones[rows]])]
    bones = np.flatnonzero(model.components == leg)
    hip = world[freedoms.bones[top], :3, 3]
    heads = world[bones, :3, 3]
    tails = heads + world[bones, :3, 1] * model.skeleton.lengths[bones, None]
    axes = fit.axes_at(world).body
    target = _plane_point(fit, pixel, hip, axes[:, 2])
    if target is None:
        return delta
    along = np.concatenate([heads, tails]).mean(axis=0) - hip
    towards = target - hip
    a = np.arctan2(along @ axes[:, 1], along @ axes[:, 0])
    b = np.arctan2(towards @ axes[:, 1], towards @ axes[:, 0])
    delta[top] = (b - a + np.pi) % (2 * np.pi) - np.pi
    return delta


def reach_uncovered(fit, best, motion):
    """The largest subject region the model leaves uncovered (a leg stepping out while the
    model's leg stayed with its partner, or folded into the body): each leg of the pair whose top
    is nearest the region is turned to point into it and refitted; kept when its data cost is
    `swap_margin` lower. The turn itself is not carried on as motion (as a swap's exchange is not)."""
    settings, model = fit.settings, fit.model
    regions = uncovered_regions(fit, best) if best.model_mask is not None else ()
    if not len(regions):
        return best, motion
    pixel = regions[0]
    fit.counts["reach_tests"] = fit.counts.get("reach_tests", 0) + 1
    distance = {}
    for leg in (LEFT_FORELEG, RIGHT_FORELEG, LEFT_HIND_LEG, RIGHT_HIND_LEG):
        bones = np.flatnonzero(model.components == leg)
        if len(bones):
            top = best.world[bones[np.argmin(model.depth[bones])], :3, 3]
            distance[leg] = float(np.linalg.norm(project(fit.P, top[None])[0][0] - pixel))
    if not distance:
        return best, motion
    pair = min(LEG_PAIRS, key=lambda p: min(distance.get(leg, np.inf) for leg in p))
    reference, reference_motion = best, motion
    for leg in pair:
        delta = reach_increment(fit, reference.world, leg, pixel)
        if not delta.any():
            continue
        other, other_total = fit.refit(reference.basis, reference.world, delta, settings.reach_iterations,
                                       rival=best.cost)
        if other.cost < best.cost * (1 - settings.swap_margin):
            best = fit.with_outline(other)
            motion = reference_motion + other_total
            fit.counts["reached"] = fit.counts.get("reached", 0) + 1
    return best, motion
