"""Contour error of a bone (Eq. 1), distance to the previous frame (Eq. 2), T(E) and the
rotation direction of Algorithm 2.

For a model contour point c of bone B = (j1, j2), projected to the image: o is the foot of the
perpendicular from c onto segment j1j2; if it falls outside, the foot on B's child bone B' is
tried, and failing that o is the nearer of j1, j2. s is the crossing of the ray from o through c
with the component's subject contour nearest c, and d = |so| - |co| (positive: the subject reaches
farther from the bone than the model). Points on the right of the directed line j1 -> j2
(cross(j2 - j1, c - j1) > 0 with y down) give E_p, points on its left E_n:

    e = mean(d),  ed = mean(|d|),  E = (e, ed),  invalid with fewer than `min_intersections`.

The subject contour is the outer outline of the mask (holes filled); the ray is marched through
the mask in `ray_step` pixel steps up to `ray_search` pixels each way from c, and each change of
the mask value is placed exactly where the ray leaves the pixel, so on straight pixel edges d is
exact. A crossing counts for a component when the outline point nearest it carries the component.
Side index 0 is E_p, 1 is E_n throughout.
"""

from dataclasses import dataclass

import cv2
import numpy as np

from .silhouette import fill_holes, outer_outline

POSITIVE, NEGATIVE = 0, 1
STRETCH_PX = 1.5   # the ray search looks at its samples in stretches of 2 * STRETCH_PX pixels
COMPONENT_BITS = np.left_shift(1, np.arange(7)).astype(np.uint8)


@dataclass
class ContourErrors:
    """E_p and E_n of every bone: columns are (positive, negative) sides."""

    e: np.ndarray        # (J, 2) mean signed difference, pixels
    ed: np.ndarray       # (J, 2) mean absolute difference, pixels
    count: np.ndarray    # (J, 2) number of points that found an intersection
    valid: np.ndarray    # (J, 2) bool: count >= min_intersections

    @classmethod
    def empty(cls, bone_count):
        zeros = np.zeros((bone_count, 2))
        return cls(zeros.copy(), zeros.copy(), np.zeros((bone_count, 2), np.int64), np.zeros((bone_count, 2), bool))

    def take(self, bones):
        return ContourErrors(self.e[bones], self.ed[bones], self.count[bones], self.valid[bones])


@dataclass
class SubjectContour:
    """The subject's outline on one frame, split into components (bit k set = component k)."""

    filled: np.ndarray          # (H, W) bool, holes filled
    outline: np.ndarray         # (N, 2) int pixels
    outline_bits: np.ndarray    # (N,) uint8 component bits per outline pixel
    bits_map: np.ndarray        # (H, W) uint8: bits of the outline pixel nearest each pixel
    pad: int = 88               # flat copies with a border of `pad` pixels, for the ray search
    padded_filled: np.ndarray = None
    padded_bits: np.ndarray = None

    def __post_init__(self):
        if self.padded_filled is None:
            self.padded_filled = np.pad(self.filled, self.pad).ravel()
            self.padded_bits = np.pad(self.bits_map, self.pad).ravel()
        self._near = {}

    @property
    def stride(self):
        return self.filled.shape[1] + 2 * self.pad

    def near_bits(self, radius):
        """Flat padded uint8: bit k set where some pixel within `radius` (centre to centre) could be
        the inside pixel of a crossing that counts for component k (filled, next to an unfilled
        pixel, its nearest outline pixel carrying k). Cached per radius."""
        if radius not in self._near:
            shape = (self.filled.shape[0] + 2 * self.pad, self.stride)
            filled = self.padded_filled.reshape(shape)
            bits = self.padded_bits.reshape(shape)
            border = filled & cv2.dilate((~filled).view(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
            reach = int(np.floor(radius))
            offsets = np.arange(-reach, reach + 1)
            kernel = (offsets[:, None] ** 2 + offsets[None] ** 2 <= radius * radius).astype(np.uint8)
            near = np.zeros(shape, np.uint8)
            for bit in COMPONENT_BITS:
                seeds = border & ((bits & bit) != 0)
                if seeds.any():
                    near |= cv2.dilate(seeds.view(np.uint8), kernel) * bit
            self._near[radius] = near.ravel()
        return self._near[radius]


def component_bits_map(outline, bits, shape):
    """(H, W) uint8: for every pixel, the component bits of the nearest outline pixel."""
    height, width = shape
    if not len(outline):
        return np.zeros(shape, np.uint8)
    seeds = np.ones(shape, np.uint8)
    seeds[outline[:, 1], outline[:, 0]] = 0
    _, labels = cv2.distanceTransformWithLabels(seeds, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL)
    lookup = np.zeros(labels.max() + 1, np.uint8)
    # several outline points may share a pixel: a pixel carries all their components
    np.bitwise_or.at(lookup, labels[outline[:, 1], outline[:, 0]], bits)
    return lookup[labels]


def nearest_labels(targets, seeds_xy, seed_values, shape, max_distance=None):
    """For each target pixel (N, 2), the value of the nearest seed point (M, 2) (-1 if none, or
    if it is farther than max_distance)."""
    result = np.full(len(targets), -1, np.int64)
    if not len(seeds_xy) or not len(targets):
        return result
    height, width = shape
    seeds = np.ones(shape, np.uint8)
    sx = np.clip(np.floor(seeds_xy[:, 0]).astype(np.int64), 0, width - 1)
    sy = np.clip(np.floor(seeds_xy[:, 1]).astype(np.int64), 0, height - 1)
    seeds[sy, sx] = 0
    distance, labels = cv2.distanceTransformWithLabels(seeds, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL)
    lookup = np.full(labels.max() + 1, -1, np.int64)
    lookup[labels[sy, sx]] = seed_values  # seeds sharing a pixel: the last one stands for it
    result = lookup[labels[targets[:, 1], targets[:, 0]]]
    if max_distance is not None:
        result[distance[targets[:, 1], targets[:, 0]] > max_distance] = -1
    return result


def subject_contour(mask, model_xy, model_components, *, boxes=None, max_distance=None, pad=88):
    """The subject's outline with components: each outline pixel takes the component of the
    nearest model contour point (the previous frame's pose), unless the artist drew boxes.

    boxes: {component: [(x0, y0, x1, y1), ...]} in pixels; a component with boxes gets exactly the
    outline pixels inside them (the paper's square selection), and those pixels leave the
    components the automatic choice gave them.
    """
    filled = fill_holes(mask)
    outline = outer_outline(filled)
    nearest = nearest_labels(outline, np.asarray(model_xy, float), np.asarray(model_components), filled.shape, max_distance)
    bits = np.where(nearest >= 0, np.left_shift(1, np.maximum(nearest, 0)), 0).astype(np.uint8)
    if boxes:
        centre = outline + 0.5
        claimed = np.zeros((len(outline), len(COMPONENT_BITS)), bool)
        for component, rectangles in boxes.items():
            for x0, y0, x1, y1 in rectangles:
                claimed[:, component] |= ((centre[:, 0] >= min(x0, x1)) & (centre[:, 0] <= max(x0, x1))
                                          & (centre[:, 1] >= min(y0, y1)) & (centre[:, 1] <= max(y0, y1)))
        boxed = np.uint8(sum(1 << c for c in boxes))
        bits &= ~boxed                     # a boxed component has only what its boxes hold
        bits[claimed.any(axis=1)] = 0      # and what they hold leaves the automatic components
        bits |= (claimed * COMPONENT_BITS).sum(axis=1).astype(np.uint8)
    return SubjectContour(filled, outline, bits, component_bits_map(outline, bits, filled.shape),
                          pad=pad)


def feet(points, j1, j2, child_j1, child_j2, has_child):
    """Foot o of each point (n, 2) on its bone segment j1 j2 (n, 2 each), else on the child's
    segment, else the nearer endpoint (Step 6). Returns o (n, 2)."""
    return feet_and_sides(points, j1, j2, child_j1, child_j2, has_child)[0]


def sides(points, j1, j2):
    """(n,) POSITIVE (right of j1 -> j2, y down), NEGATIVE (left), or -1 on the line."""
    cross = (j2[:, 0] - j1[:, 0]) * (points[:, 1] - j1[:, 1]) - (j2[:, 1] - j1[:, 1]) * (points[:, 0] - j1[:, 0])
    return _side(cross)


def _side(cross):
    return np.where(cross > 0, POSITIVE, np.where(cross < 0, NEGATIVE, -1))


def feet_and_sides(points, j1, j2, child_j1, child_j2, has_child):
    """feet() and sides(points, j1, j2) in one go."""
    return segment_feet_and_sides(points, np.stack([j1, j2, child_j1, child_j2], axis=1), has_child)


def segment_feet_and_sides(points, segments, has_child):
    """feet_and_sides with the four joints of each point as segments (n, 4, 2): j1, j2, child j1,
    child j2. Works on (axis, segment, point) arrays so every operation runs along the long axis."""
    p = points.T[:, None]                                          # (2, 1, n)
    joints = segments.transpose(2, 1, 0)                           # (2 axes, 4, n)
    a = joints[:, 0::2]                                            # j1, child j1
    ab = joints[:, 1::2] - a
    to_a = p - a
    length2 = ab[0] * ab[0] + ab[1] * ab[1]
    degenerate = length2 <= 0
    u = (to_a[0] * ab[0] + to_a[1] * ab[1]) / np.where(degenerate, 1.0, length2)
    u[degenerate] = -1.0
    on = (u >= 0) & (u <= 1)
    on[1] &= has_child
    foot = a + u * ab
    j2 = joints[:, 1]
    to_j2 = p[:, 0] - j2
    nearer = np.where(to_a[0, 0] * to_a[0, 0] + to_a[1, 0] * to_a[1, 0] <= to_j2[0] * to_j2[0] + to_j2[1] * to_j2[1],
                      a[:, 0], j2)
    o = np.where(on[0], foot[:, 0], np.where(on[1], foot[:, 1], nearer))
    return o.T, _side(ab[0, 0] * to_a[1, 0] - ab[1, 0] * to_a[0, 0])


def ray_differences(points, o, component_bits, subject, *, ray_search=40.0, ray_step=0.5):
    """d = |so| - |co| for every point (n,) and whether the ray met the component's contour.

    component_bits (n,): the bit of each point's component. The ray is sampled every `ray_step`
    from c, up to `ray_search` each way. Only stretches of it that pass near a crossing that could
    count (`SubjectContour.near_bits`) are sampled finely; the answer is the same as sampling it
    all (every change of the mask value between two samples lies in such a stretch)."""
    n = len(points)
    found = np.zeros(n, bool)
    d = np.zeros(n)
    ray = points - o
    reach = np.sqrt((ray * ray).sum(axis=1))
    pad, stride = subject.pad, subject.stride
    height, width = subject.filled.shape
    if pad < 2 * ray_search + 3:
        raise ValueError("the subject's padding is too small for this ray search")
    # a point farther than the search from the image cannot reach it: its rays stay outside
    usable = (reach > 1e-9) & ((points > -ray_search - 1) & (points < (width + ray_search + 1,
                                                                         height + ray_search + 1))).all(axis=1)
    index = np.flatnonzero(usable)
    if not len(index):
        return d, found
    c, reach, bits = points[index], reach[index], component_bits[index]
    direction = ray[index] / reach[:, None]
    steps = int(np.ceil(ray_search / ray_step))
    # stretches of 2 half + 1 samples (2 * half pairs) around every (2 half)-th sample; a stretch
    # holds a counting change only if its middle sample's pixel centre is within half * ray_step
    # + sqrt(2) of that change's inside pixel centre
    half = max(1, int(round(STRETCH_PX / ray_step)))
    centre = 2 * half * np.arange(-((steps + half) // (2 * half)), (steps + half) // (2 * half) + 1)
    near = subject.near_bits(half * ray_step + np.sqrt(2.0) + 1e-6)

    # arrays are (axis, sample, point): numpy is quick along the long point axis
    c_axes, direction_axes = np.ascontiguousarray(c.T), np.ascontiguousarray(direction.T)

    def pixels(rows, sample):
        """floor(c + t direction) (2, samples, rows) of the samples (samples, rows), as whole floats."""
        position = (ray_step * sample)[None] * direction_axes[:, None, rows]
        position += c_axes[:, None, rows]
        return np.floor(position, out=position)

    def flat(rows, sample):
        x, y = pixels(rows, sample)
        y *= stride
        y += x
        y += pad * stride + pad
        return y.astype(np.int64)

    coarse = flat(slice(None), np.clip(centre, -steps, steps)[:, None])
    stretch, rows = np.nonzero(near[coarse] & bits)
    if not len(rows):
        return d, found
    pair = centre[stretch] + np.arange(-half, half)[:, None]                # (2 half, stretches) first samples
    samples = flat(rows, np.clip(np.concatenate([pair, pair[-1:] + 1]), -steps, steps))
    value = subject.padded_filled[samples]
    change = (value[1:] != value[:-1]) & (pair >= -steps) & (pair < steps)
    k, which = np.nonzero(change)
    # the inside sample of each change carries the component bits of the nearest outline pixel
    inside = np.where(value[k, which], samples[k, which], samples[k + 1, which])
    first_sample = pair[k, which]
    middle = ray_step * first_sample + 0.5 * ray_step
    row = rows[which]
    ours = ((subject.padded_bits[inside] & bits[row]) != 0) & (middle > -reach[row])
    row, first_sample, middle = row[ours], first_sample[ours], middle[ours]
    if not len(row):
        return d, found
    # per point the change nearest c; of two as near, the one behind c (the lower sample)
    order = np.lexsort((first_sample, np.abs(middle), row))
    row, first_sample = row[order], first_sample[order]
    first = np.r_[True, row[1:] != row[:-1]]
    row, first_sample = row[first], first_sample[first]
    # place the crossing where the ray leaves the pixel of the sample before the change
    pixel = pixels(row, first_sample[None])[:, 0].T
    along = direction[row]
    with np.errstate(divide="ignore", invalid="ignore"):
        exits = (pixel + (along > 0) - c[row]) / along
    crossing = np.where(along != 0, exits, np.inf).min(axis=1)
    good = crossing > -reach[row]
    d[index[row[good]]] = crossing[good]
    found[index[row[good]]] = True
    return d, found


def bone_errors(point_bones, point_sides, d, found, bone_count, min_intersections):
    """Group per-point differences into E_p, E_n per bone (Eq. 1)."""
    keep = found & (point_sides >= 0) & (point_bones >= 0)
    slot = point_bones[keep] * 2 + point_sides[keep]
    size = bone_count * 2
    count = np.bincount(slot, minlength=size)
    total = np.bincount(slot, weights=d[keep], minlength=size)
    absolute = np.bincount(slot, weights=np.abs(d[keep]), minlength=size)
    e = total / np.maximum(count, 1)
    ed = absolute / np.maximum(count, 1)
    count = count.reshape(bone_count, 2)
    return ContourErrors(e.reshape(bone_count, 2), ed.reshape(bone_count, 2), count, count >= min_intersections)


def previous_distance(e, ed, e_previous, ed_previous, weight=2.0):
    """Eq. 2: D(E) = w^k (|e - e'|, |ed - ed'|), k = 1 when e and e' have opposite signs."""
    e, ed, e_previous, ed_previous = (np.asarray(v, np.float64) for v in (e, ed, e_previous, ed_previous))
    scale = np.where(e * e_previous < 0, weight, 1.0)
    return scale * np.abs(e - e_previous), scale * np.abs(ed - ed_previous)


def distance_norm(e, ed, e_previous, ed_previous, weight=2.0):
    """||D(E)|| = d1 + d2."""
    d1, d2 = previous_distance(e, ed, e_previous, ed_previous, weight)
    return d1 + d2


def scalar_distance_norm(e, ed, e_previous, ed_previous, weight=2.0):
    """distance_norm of plain numbers, the same operations without numpy's per-call cost."""
    scale = weight if e * e_previous < 0 else 1.0
    return scale * abs(e - e_previous) + scale * abs(ed - ed_previous)


def torso_error(errors, previous, bones, weight=2.0, invalid_penalty=40.0):
    """T(E) = sum over the torso bones of ||D(E_p)|| + ||D(E_n)||.

    A side invalid on the previous frame has no reference and adds nothing; a side valid then but
    invalid now adds `invalid_penalty` (so losing the contour is never a reduction)."""
    bones = np.asarray(bones, np.int64)
    now, before = errors.take(bones), previous.take(bones)
    norm = distance_norm(now.e, now.ed, before.e, before.ed, weight)
    cost = np.where(before.valid, np.where(now.valid, norm, invalid_penalty), 0.0)
    return float(cost.sum())


def choose_side(errors, previous, bone):
    """Algorithm 1's pick: of the sides valid now and on the previous frame, the one with the
    smaller |ed - |e|| (the more consistent side); None when neither is usable."""
    return pick_side(errors.e[bone], errors.ed[bone], errors.valid[bone] & previous.valid[bone])


def pick_side(e, ed, usable):
    """choose_side on one bone's (E_p, E_n) values: the usable side with the smaller |ed - |e||,
    E_p on a tie, None when neither is usable."""
    best = None
    for side in (POSITIVE, NEGATIVE):
        if usable[side]:
            spread = abs(ed[side] - abs(e[side]))
            if best is None or spread < best[0]:
                best = (spread, side)
    return None if best is None else best[1]


def rotation_direction(side, e, e_previous):
    """Algorithm 2: +1 (towards the bone's right side in the image) or -1. For E_p positive when
    e > e', for E_n the opposite."""
    positive = 1 if e > e_previous else -1
    return positive if side == POSITIVE else -positive
