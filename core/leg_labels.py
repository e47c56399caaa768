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

The pairs are decided one at a time, then together through the gait. A pair's labels may be
wrong over a whole stride where its other labelling fits the silhouette worse (the Shiba Inu's
hind legs held exchanged over frames 4-16), and neither its motion nor its data term can tell.
In a regular gait the pairs keep a phase relation: the fore pair's swing (how far its left leg
reaches ahead of its right, along the body's heading in the image) follows the hind pair's
some frames later, with a fixed gain (a walk, a trot and a pace differ in the lag and the sign,
so both are learned from the run, `gait_relation`). Where the run shows such a relation, the
energy gains one term per frame,

    gait_weight * (fore swing_t - gain * hind swing_(t + lag))^2 / var(fore swing),

and the pairs are decided again one at a time, the other held: of the two, the one whose
energy falls more takes its new labelling, up to `GAIT_STEPS` times (`with_gait`). The term
only couples the pairs: exchanging both pairs' labels keeps it, so the anchor and the data
still decide which way round the legs are. A gallop's swings are too irregular for the
relation, and frames where the body is seen end-on (`SIDE_ON`) show no swing; the pass
leaves both alone.
"""

import numpy as np

from .fit import joints_of
from .skeleton import forward_kinematics

GAIT_CORRELATION = 0.7   # the least correlation of the pairs' swings that counts as a gait
GAIT_FRAMES = 20         # ... over at least this many frames
GAIT_SIGN = 0.25         # ... and of the swings themselves at its lag, for its sign to be known
GAIT_STEPS = 4           # re-decisions of a pair with the gait term, at most
SIDE_ON = 0.5            # body length seen (shoulder to hip, in leg lengths) below which a frame shows no swing
SAMPLED_FINELY = 0.09    # a pair's bone ends moving at most this (leg lengths a frame, median) are sampled finely


def _leg_ends(model, heads, tails, component):
    """(image position of the leg's top head, (k, 2) its bone heads and tails relative to it,
    the leg's length: its farthest end from the top)."""
    bones = np.flatnonzero(model.components == component)
    top = heads[bones[np.argmin(model.depth[bones])]]
    ends = np.concatenate([heads[bones], tails[bones]]) - top
    return top, ends, np.sqrt((ends ** 2).sum(axis=1)).max()


def leg_offsets(model, world, P, pair):
    """(K, 2) image positions of the pair's bone heads and tails relative to their leg's top
    head (both legs, left then right), and the legs' mean length in pixels."""
    heads, tails = joints_of(model, world, P)
    legs = [_leg_ends(model, heads, tails, component) for component in pair]
    return np.concatenate([ends for _, ends, _ in legs]), max(float(np.mean([length for *_, length in legs])), 1e-9)


def body_heading(model, world, P, pairs):
    """(2,) unit image direction from the hind legs' tops to the fore legs' tops, and that
    distance in the legs' mean length (small where the body is seen end-on)."""
    heads, tails = joints_of(model, world, P)
    legs = [[_leg_ends(model, heads, tails, component) for component in pair] for pair in pairs]
    fore, hind = (np.mean([top for top, _, _ in pair], axis=0) for pair in legs)
    forward = fore - hind
    distance = float(np.sqrt(forward @ forward))
    length = np.mean([length for pair in legs for *_, length in pair])
    return forward / max(distance, 1e-9), distance / max(float(length), 1e-9)


def swing(offsets, heading):
    """(T,) how far a pair's left leg reaches ahead of its right along the body's heading in
    the image ((T, 2) unit, NaN where the body is end-on): the mean of its bone ends' offsets
    (`leg_offsets`, left leg first) minus the right leg's. Exchanging the labels turns its sign."""
    half = offsets.shape[1] // 2
    ahead = offsets[:, :half].mean(axis=1) - offsets[:, half:].mean(axis=1)
    return (ahead * heading).sum(axis=1)


def stride(values, least):
    """Frames of the strongest repeat of a series (NaN: not seen): the lag of its
    autocorrelation's highest peak after its first fall below zero, each lag over at least
    `least` frames seen at both ends; None when it never falls."""
    seen = np.isfinite(values)
    if np.count_nonzero(seen) < least:
        return None
    centred = np.where(seen, values - values[seen].mean(), 0.0)
    correlation = []
    for k in range(len(values)):
        both = np.count_nonzero(seen[:len(values) - k] & seen[k:])
        if both < least:
            break
        correlation.append(centred[:len(values) - k] @ centred[k:] / both)
    below = np.flatnonzero(np.array(correlation) < 0)
    if not len(below):
        return None
    return int(below[0] + np.argmax(correlation[below[0]:]))


def _correlation(a, b):
    """Pearson correlation of two series of the same length (0 where either is constant)."""
    spread = np.sqrt(np.var(a) * np.var(b))
    return float(np.mean((a - a.mean()) * (b - b.mean())) / spread) if spread > 0 else 0.0


def gait_relation(fore, hind, least=GAIT_FRAMES, correlation=GAIT_CORRELATION):
    """(lag, gain) with fore[t] ~ gain * hind[t + lag] for two pairs' swings (NaN: not seen),
    or None when they show no gait.

    The lag is found on the swings' sizes, which a pair's wrong labels leave as they are: the
    lag, within a quarter stride, where |fore| and |hind| correlate best, at least `correlation`
    over at least `least` frames. (A size repeats every half stride: the fore pair's.) The gain
    is the ratio of the swings' sizes there, the same read either way (fore from hind, hind
    from fore). Its sign comes from the swings themselves, so from the labels most frames
    have; where the swings at that lag correlate less than `GAIT_SIGN` either way, the labels
    are too mixed to tell the sign, and there is no relation either."""
    size_f, size_h = np.abs(fore), np.abs(hind)
    half = stride(size_f, least)
    if half is None:
        return None
    best = None
    for lag in range(-(half // 2), half // 2 + 1):
        t = np.arange(max(0, -lag), min(len(fore), len(hind) - lag))
        t = t[np.isfinite(fore[t]) & np.isfinite(hind[t + lag])]
        if len(t) < least:
            continue
        r = _correlation(size_f[t], size_h[t + lag])
        if r >= correlation and (best is None or r > best[0]):
            best = (r, lag, t)
    if best is None:
        return None
    _, lag, t = best
    f, h = fore[t], hind[t + lag]
    signed = _correlation(f, h)
    if abs(signed) < GAIT_SIGN:
        return None
    return lag, float(np.sign(signed) * np.sqrt((f @ f) / (h @ h)))


def _terms(tracked, other, extra_cost, data_weight, gait_cost):
    """Both labellings' positions (2, T, K, 2) in units of the tracked labelling's median
    acceleration, and each frame's cost of each labelling (2, T)."""
    count = len(tracked)
    positions = np.stack([tracked, other])
    if count > 2:
        own = tracked[2:] - 2 * tracked[1:-1] + tracked[:-2]
        positions = positions / np.sqrt(max(float(np.median((own ** 2).sum(axis=(1, 2)))), 1e-12))
    extra_cost = np.asarray(extra_cost, float)
    unary = np.stack([np.zeros(count), np.where(np.isfinite(extra_cost), data_weight * extra_cost, np.inf)])
    return positions, unary if gait_cost is None else unary + gait_cost


def labelling_energy(tracked, other, extra_cost, data_weight, switch_cost, largest, chosen, gait_cost=None):
    """The module's energy of one labelling of every frame, `chosen` (T,) bool, as
    `choose_labellings` minimizes it."""
    positions, unary = _terms(tracked, other, extra_cost, data_weight, gait_cost)
    pick = np.asarray(chosen, np.int64)
    frames = np.arange(len(pick))
    path = positions[pick, frames]
    energy = unary[pick[1:], frames[1:]].sum() + switch_cost * np.count_nonzero(np.diff(pick))
    if len(pick) > 2:
        acceleration = path[2:] - 2 * path[1:-1] + path[:-2]
        energy += np.minimum((acceleration ** 2).sum(axis=(1, 2)), largest).sum()
    return float(energy)


def choose_labellings(tracked, other, extra_cost, data_weight, switch_cost, largest, gait_cost=None):
    """The labelling of each frame that minimizes the module's energy.

    tracked, other: (T, K, 2) offsets of the tracked and the other labelling, already divided by
    the legs' length; index 0 is the anchor (its labelling is kept). extra_cost: (T,), inf where
    a frame has no other labelling. gait_cost: (2, T) the gait term of each labelling (tracked,
    other) or None. Returns (T,) bool: True where the other labelling is chosen.
    """
    count = len(tracked)
    chosen = np.zeros(count, np.int64)
    if count < 2:
        return chosen.astype(bool)
    positions, unary = _terms(tracked, other, extra_cost, data_weight, gait_cost)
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


def relabelled(model, start_basis, start_P, bases, alternatives, projections, pairs, data_weight, switch_cost, largest,
               gait_weight=0.0):
    """The run's bases with each pair's labelling chosen over the whole run.

    bases: (T, J, 4, 4) tracked; alternatives: per frame, per pair its other labelling (a
    silhouette_tracker.OtherLabelling) or None; projections: per frame 3x4; pairs: the fore
    pair, then the hind pair; gait_weight: the gait term's (0: each pair alone). Returns (new
    bases, (T,) bool: the frame changed).

    A pair the run samples finely (`sampled_finely`) is decided on its other labelling as
    the image shows it; a pair sampled coarsely on the one with its joint angles exchanged,
    which fits the silhouette a little worse and so lets only a clear bounce change the
    labels (docs/tracker_beyond.md, fourteenth session).
    """
    bases = np.array(bases, np.float64)
    changed = np.zeros(len(bases), bool)
    if not len(bases):
        return bases, changed
    worlds = [forward_kinematics(model.skeleton, basis, root=model.armature_matrix) for basis in bases]
    start_world = forward_kinematics(model.skeleton, np.asarray(start_basis, np.float64), root=model.armature_matrix)
    built = {way: [None if options is None else tuple(None if o is None else getattr(o, way) for o in options)
                   for options in alternatives] for way in ("in_image", "by_angles")}
    series = labelling_series(model, start_world, start_P, worlds, built["in_image"], projections, pairs)
    coarse = [p for p in series if not sampled_finely(series[p][0])]
    if coarse:
        by_angles = labelling_series(model, start_world, start_P, worlds, built["by_angles"], projections, pairs)
        series.update({p: by_angles[p] for p in coarse})
    weights = data_weight, switch_cost, largest
    chosen = {p: choose_labellings(*series[p], *weights) for p in series}
    if gait_weight > 0 and len(series) == 2:
        headings = []
        for world, P in zip([start_world] + worlds, [start_P] + list(projections)):
            heading, length = body_heading(model, world, P, pairs)
            headings.append(heading if length >= SIDE_ON else np.full(2, np.nan))
        chosen = with_gait(series, np.array(headings), chosen, weights, gait_weight)
    for p, pick in chosen.items():
        bones = np.isin(model.components, pairs[p])
        read = built["by_angles" if p in coarse else "in_image"]
        for t in np.flatnonzero(pick[1:]):
            bases[t][bones] = read[t][p][0][bones]
        changed |= pick[1:]
    return bases, changed


def sampled_finely(tracked, most=SAMPLED_FINELY):
    """True when the frames sample a pair's swing finely enough for the motion term to tell a
    bounce from a swing: its bone ends (T, K, 2, in leg lengths) move at most `most` leg
    lengths a frame (median over the run). Walks move 0.03-0.06; a gallop at 25 frames/s,
    turning its legs 20-30 degrees a frame, 0.11-0.14, and between two such frames a swing
    through a crossing and a bounce back look much alike."""
    if len(tracked) < 2:
        return True
    moved = np.sqrt(((tracked[1:] - tracked[:-1]) ** 2).sum(axis=2)).mean(axis=1)
    return bool(np.median(moved) <= most)


def labelling_series(model, start_world, start_P, worlds, alternatives, projections, pairs):
    """Per pair the rig has (by index in `pairs`): (tracked, other, extra) over the anchor and
    the run's frames, as `choose_labellings` takes them."""
    series = {}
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
        series[p] = (np.array(tracked), np.array(other), np.array(extra))
    return series


def with_gait(series, headings, chosen, weights, gait_weight):
    """The fore (0) and hind (1) pairs' labellings decided again with the gait term (module
    docstring), when the labellings chosen alone show a gait; otherwise `chosen` as it is.
    headings: (T, 2) the body's image heading per frame (NaN: seen end-on).

    The term couples frame t of the fore pair with frame t + lag of the hind pair. At each step
    each pair is decided again with the other held, and the one of the two whose energy (its own
    plus the term) falls more takes its new labelling; it stops when neither falls, so which
    pair yields is what costs less, not an order."""
    swings = {p: np.stack([swing(tracked, headings), swing(other, headings)])
              for p, (tracked, other, _) in series.items()}

    def swing_of(p, pick):
        return np.where(pick, swings[p][1], swings[p][0])

    relation = gait_relation(swing_of(0, chosen[0]), swing_of(1, chosen[1]))
    if relation is None:
        return chosen
    lag, gain = relation
    count = len(headings)
    spread = max(float(np.nanvar(swing_of(0, chosen[0]))), 1e-12)
    fore_frames = np.arange(max(0, -lag), min(count, count - lag))     # fore frame t meets hind frame t + lag

    def gait_cost(p, other_pick):
        """(2, T) the term for each labelling of pair p on its frames, the other pair's held."""
        cost = np.zeros((2, count))
        held = swing_of(1 - p, other_pick)
        if p == 0:
            gap = swings[0][:, fore_frames] - gain * held[fore_frames + lag]
            frames = fore_frames
        else:
            gap = held[fore_frames] - gain * swings[1][:, fore_frames + lag]
            frames = fore_frames + lag
        cost[:, frames] = np.where(np.isfinite(gap), gait_weight * gap ** 2 / spread, 0.0)
        return cost

    chosen = dict(chosen)
    for _ in range(GAIT_STEPS):
        best = None
        for p in (0, 1):
            cost = gait_cost(p, chosen[1 - p])
            pick = choose_labellings(*series[p], *weights, gait_cost=cost)
            fall = (labelling_energy(*series[p], *weights, chosen[p], cost)
                    - labelling_energy(*series[p], *weights, pick, cost))
            if fall > 1e-9 and (best is None or fall > best[0]):
                best = (fall, p, pick)
        if best is None:
            break
        chosen[best[1]] = best[2]
    return chosen
