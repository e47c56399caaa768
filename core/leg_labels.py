"""Leg labels over a finished run, decided with the frames after each frame as well as before.

The silhouette tracker commits to a labelling of each leg pair frame by frame (its beam looks
four frames ahead and never revises a returned frame). A side-on silhouette barely tells a
pair's two labellings apart, so a wrong one can hold for a stretch of frames until the legs
cross again. Over the whole run the motion tells: legs swing through each other and keep
going, so the right labelling moves smoothly and the wrong one bounces at every crossing.

Each tracked frame brings the pair's other labelling (its in-plane joint angles exchanged and
refitted, `silhouette_tracker.other_labellings`). Per pair, a Viterbi pass over the two
labellings of every frame picks the sequence with the least

    sum_t min(|a_t|^2 / A, largest) + data_weight * extra_cost_t + switch_cost * (labelling changes)

a_t: the second difference over frames t-2..t of the pair's bone ends relative to their leg's
top, in image pixels over the legs' length on frame t; A: the median |a_t|^2 of the tracked
labelling, so the motion term counts in the run's own jerkiness (a gallop filmed at 25 frames/s
turns its legs 20-30 degrees a frame, and bounces there tell less than in a walk); `largest`
caps one frame's term, so that one jump of the tracked legs (a glitch, not a bounce at a
crossing) does not buy a long stretch of a labelling the silhouette fits worse; extra_cost_t:
how much more the other labelling's silhouette costs, as a share of the tracked pose's. The
run's start pose (the artist's or the fit's) anchors the first frame's labelling.
"""

import numpy as np

from .fit import joints_of
from .skeleton import forward_kinematics


def leg_offsets(model, world, P, pair):
    """(K, 2) image positions of the pair's bone heads and tails relative to their leg's top
    head (both legs, left then right), and the legs' mean length in pixels."""
    heads, tails = joints_of(model, world, P)
    offsets, lengths = [], []
    for component in pair:
        bones = np.flatnonzero(model.components == component)
        top = heads[bones[np.argmin(model.depth[bones])]]
        ends = np.concatenate([heads[bones], tails[bones]]) - top
        offsets.append(ends)
        lengths.append(np.sqrt((ends ** 2).sum(axis=1)).max())
    return np.concatenate(offsets), max(float(np.mean(lengths)), 1e-9)


def choose_labellings(tracked, other, extra_cost, data_weight, switch_cost, largest):
    """The labelling of each frame that minimizes the module's energy.

    tracked, other: (T, K, 2) offsets of the tracked and the other labelling, already divided by
    the legs' length; index 0 is the anchor (its labelling is kept). extra_cost: (T,), inf where
    a frame has no other labelling. Returns (T,) bool: True where the other labelling is chosen.
    """
    count = len(tracked)
    chosen = np.zeros(count, np.int64)
    if count < 2:
        return chosen.astype(bool)
    positions = np.stack([tracked, other])                       # (2, T, K, 2)
    if count > 2:
        own = tracked[2:] - 2 * tracked[1:-1] + tracked[:-2]
        positions = positions / np.sqrt(max(float(np.median((own ** 2).sum(axis=(1, 2)))), 1e-12))
    extra_cost = np.asarray(extra_cost, float)
    unary = np.stack([np.zeros(count), np.where(np.isfinite(extra_cost), data_weight * extra_cost, np.inf)])
    # states over pairs of frames (labelling at t-1, labelling at t); cost of reaching each
    cost = np.full((2, 2), np.inf)
    cost[0, :] = unary[:, 1] + switch_cost * np.arange(2)
    back = []
    for t in range(2, count):
        a = positions[:, t - 2][:, None, None]                   # (2, 1, 1, K, 2)
        b = positions[:, t - 1][None, :, None]
        c = positions[:, t][None, None, :]
        acceleration = np.minimum(((c - 2 * b + a) ** 2).sum(axis=(-1, -2)), largest)  # labellings at t-2, t-1, t
        total = cost[:, :, None] + acceleration + unary[None, None, :, t] + switch_cost * (
            np.arange(2)[None, :, None] != np.arange(2)[None, None, :])
        best_first = np.argmin(total, axis=0)                    # (2, 2): best labelling at t-2
        back.append(best_first)
        cost = np.take_along_axis(total, best_first[None], axis=0)[0]
    previous, last = np.unravel_index(np.argmin(cost), cost.shape)
    chosen[count - 1], chosen[count - 2] = last, previous
    for t in range(count - 1, 1, -1):
        chosen[t - 2] = back[t - 2][chosen[t - 1], chosen[t]]
    return chosen.astype(bool)


def relabelled(model, start_basis, start_P, bases, alternatives, projections, pairs, data_weight, switch_cost, largest):
    """The run's bases with each pair's labelling chosen over the whole run.

    bases: (T, J, 4, 4) tracked; alternatives: per frame, per pair (basis, extra cost share) or
    None; projections: per frame 3x4. Returns (new bases, (T,) bool: the frame changed).
    """
    bases = np.array(bases, np.float64)
    changed = np.zeros(len(bases), bool)
    if not len(bases):
        return bases, changed
    worlds = [forward_kinematics(model.skeleton, basis, root=model.armature_matrix) for basis in bases]
    start_world = forward_kinematics(model.skeleton, np.asarray(start_basis, np.float64), root=model.armature_matrix)
    for p, pair in enumerate(pairs):
        if not all(np.any(model.components == component) for component in pair):
            continue
        anchor, anchor_length = leg_offsets(model, start_world, start_P, pair)
        tracked, other, extra = [anchor / anchor_length], [anchor / anchor_length], [np.inf]
        for world, options, P in zip(worlds, alternatives, projections):
            offsets, length = leg_offsets(model, world, P, pair)
            tracked.append(offsets / length)
            option = None if options is None else options[p]
            if option is None:
                other.append(offsets / length)
                extra.append(np.inf)
                continue
            alternative = forward_kinematics(model.skeleton, option[0], root=model.armature_matrix)
            other.append(leg_offsets(model, alternative, P, pair)[0] / length)
            extra.append(option[1])
        chosen = choose_labellings(np.array(tracked), np.array(other), np.array(extra), data_weight, switch_cost,
                                   largest)[1:]
        bones = np.isin(model.components, pair)
        for t in np.flatnonzero(chosen):
            bases[t][bones] = alternatives[t][p][0][bones]
        changed |= chosen
    return bases, changed
