"""Eq. 1-3 and Algorithm 2 on hand-made 2D cases whose answers are worked out on paper.

The subject is a rectangle mask with straight pixel edges, so the crossings of the rays are exact:
rows 10..29 and columns 10..69 are inside, i.e. the region 10 <= y < 30, 10 <= x < 70 in pixel
coordinates (y down). The bone runs along y = 20 from x = 20 to x = 60 (j1 -> j2, pointing right),
so its right side (cross > 0 with y down) is below the line, y > 20.
"""

import numpy as np
import pytest

from contour_mocap.core.components import HEAD, TORSO
from contour_mocap.core.contour_error import (
    COMPONENT_BITS, NEGATIVE, POSITIVE, ContourErrors, bone_errors, choose_side, distance_norm, feet,
    previous_distance, ray_differences, rotation_direction, scalar_distance_norm, sides, subject_contour,
    torso_error,
)

SHAPE = (40, 80)


def _rectangle_subject(component=TORSO, boxes=None):
    mask = np.zeros(SHAPE, bool)
    mask[10:30, 10:70] = True
    # one model point inside the rectangle is enough for every outline pixel to take its component
    return subject_contour(mask, np.array([[40.0, 20.0]]), np.array([component]), boxes=boxes)


def _bone(n):
    j1 = np.tile([20.0, 20.0], (n, 1))
    j2 = np.tile([60.0, 20.0], (n, 1))
    return j1, j2


def test_sides_of_points_about_the_directed_bone():
    points = np.array([[30.0, 25.0], [30.0, 15.0], [30.0, 20.0]])
    j1, j2 = _bone(3)
    assert sides(points, j1, j2).tolist() == [POSITIVE, NEGATIVE, -1]
    # reversing the bone swaps the sides
    assert sides(points, j2, j1).tolist() == [NEGATIVE, POSITIVE, -1]


def test_feet_on_bone_then_child_then_nearest_endpoint():
    points = np.array([[30.0, 25.0],    # over the bone: foot (30, 20)
                       [70.0, 26.0],    # past j2, over the child (60, 20) -> (72, 20): foot (70, 20)
                       [10.0, 23.0],    # before j1, no child covers it: nearest endpoint j1
                       [75.0, 30.0]])   # past j2 and past the child's end: nearest endpoint j2
    j1, j2 = _bone(4)
    child_j1 = np.tile([60.0, 20.0], (4, 1))
    child_j2 = np.tile([72.0, 20.0], (4, 1))
    o = feet(points, j1, j2, child_j1, child_j2, np.ones(4, bool))
    assert o.tolist() == [[30.0, 20.0], [70.0, 20.0], [20.0, 20.0], [60.0, 20.0]]
    # without a child the second point falls back to j2
    o = feet(points, j1, j2, child_j1, child_j2, np.zeros(4, bool))
    assert o[1].tolist() == [60.0, 20.0]


def test_ray_difference_is_subject_reach_minus_model_reach():
    subject = _rectangle_subject()
    points = np.array([[30.5, 25.0],   # model 5 below the bone, subject edge at y = 30: d = 10 - 5 = 5
                       [30.5, 14.0],   # 6 above, subject edge at y = 10: d = 10 - 6 = 4
                       [40.5, 33.0],   # model outside the subject: |so| = 10, |co| = 13, d = -3
                       [30.5, 20.0]])  # on the bone: no ray direction
    o = np.array([[30.5, 20.0], [30.5, 20.0], [40.5, 20.0], [30.5, 20.0]])
    bits = np.full(4, COMPONENT_BITS[TORSO])
    d, found = ray_differences(points, o, bits, subject, ray_search=40.0, ray_step=0.5)
    assert found.tolist() == [True, True, True, False]
    assert d[:3].tolist() == [5.0, 4.0, -3.0]


def test_radial_ray_from_the_nearest_endpoint():
    subject = _rectangle_subject()
    # o = j1 = (20, 20); c = (14, 20): the ray goes left and meets the edge x = 10
    d, found = ray_differences(np.array([[14.0, 20.5]]), np.array([[20.0, 20.5]]),
                               np.array([COMPONENT_BITS[TORSO]]), subject)
    assert found[0] and d[0] == 4.0


def test_only_the_components_own_contour_counts():
    subject = _rectangle_subject(component=HEAD)
    d, found = ray_differences(np.array([[30.5, 25.0]]), np.array([[30.5, 20.0]]),
                               np.array([COMPONENT_BITS[TORSO]]), subject)
    assert not found[0]


def test_artist_box_overrides_the_automatic_assignment():
    # the automatic choice gives the whole outline to the head; a box gives the bottom edge to the torso
    subject = _rectangle_subject(component=HEAD, boxes={TORSO: [(0, 28, 80, 40)]})
    bits = np.array([COMPONENT_BITS[TORSO], COMPONENT_BITS[TORSO], COMPONENT_BITS[HEAD]])
    points = np.array([[30.5, 25.0], [30.5, 14.0], [30.5, 14.0]])
    o = np.array([[30.5, 20.0]] * 3)
    d, found = ray_differences(points, o, bits, subject)
    assert found.tolist() == [True, False, True]
    assert d[0] == 5.0 and d[2] == 4.0
    # the head lost the boxed pixels
    assert not (subject.outline_bits[subject.outline[:, 1] == 29] & COMPONENT_BITS[HEAD]).any()


def test_bone_errors_e_and_ed_per_side():
    bones = np.array([0, 0, 0, 0, 1])
    point_sides = np.array([POSITIVE, POSITIVE, NEGATIVE, NEGATIVE, POSITIVE])
    d = np.array([5.0, -3.0, 4.0, 2.0, 7.0])
    found = np.array([True, True, True, True, False])
    errors = bone_errors(bones, point_sides, d, found, bone_count=2, min_intersections=2)
    assert errors.e[0].tolist() == [1.0, 3.0]        # (5 - 3) / 2, (4 + 2) / 2
    assert errors.ed[0].tolist() == [4.0, 3.0]       # (5 + 3) / 2, (4 + 2) / 2
    assert errors.count.tolist() == [[2, 2], [0, 0]]
    assert errors.valid.tolist() == [[True, True], [False, False]]   # bone 1's only point missed


def test_distance_to_previous_frame_doubles_on_sign_flip():
    assert previous_distance(3.0, 4.0, 1.0, 2.5) == (2.0, 1.5)
    d1, d2 = previous_distance(-1.0, 2.0, 2.0, 3.0)        # e e' < 0: w = 2
    assert (d1, d2) == (6.0, 2.0)
    assert distance_norm(-1.0, 2.0, 2.0, 3.0) == 8.0
    assert distance_norm(-1.0, 2.0, 2.0, 3.0, weight=3.0) == 12.0
    assert distance_norm(0.0, 2.0, 2.0, 3.0) == 3.0        # e e' = 0 is no flip
    # the plain-number form the tracker's bookkeeping uses is the same arithmetic
    rng = np.random.default_rng(0)
    for e, ed, e_previous, ed_previous in rng.normal(0, 5, (200, 4)):
        assert scalar_distance_norm(e, ed, e_previous, ed_previous) == distance_norm(e, ed, e_previous, ed_previous)


def _errors(e, ed, valid):
    e, ed = np.array(e, float), np.array(ed, float)
    return ContourErrors(e, ed, np.where(valid, 10, 0), np.array(valid, bool))


def test_torso_error_sums_both_sides_of_the_torso_bones():
    now = _errors([[3.0, -1.0], [0.5, 0.5], [9.0, 9.0]], [[4.0, 2.0], [1.0, 1.0], [9.0, 9.0]],
                  [[True, True], [True, False], [True, True]])
    before = _errors([[1.0, 2.0], [0.5, 0.5], [0.0, 0.0]], [[2.5, 3.0], [1.0, 1.0], [0.0, 0.0]],
                     [[True, True], [True, True], [True, True]])
    # bone 0: (2 + 1.5) + 2 * (3 + 1) = 11.5; bone 1: 0 + penalty 7 (lost its negative side); bone 2 is not torso
    assert torso_error(now, before, [0, 1], invalid_penalty=7.0) == 18.5
    # a side with no reference on the previous frame adds nothing
    before.valid[1, 1] = False
    assert torso_error(now, before, [0, 1], invalid_penalty=7.0) == 11.5


def test_side_choice_and_algorithm_2_direction():
    # positive side: e = 3, ed = 4 -> |ed - |e|| = 1; negative: e = -2, ed = 2 -> 0: the negative side wins
    now = _errors([[3.0, -2.0]], [[4.0, 2.0]], [[True, True]])
    before = _errors([[1.0, -1.0]], [[1.0, 1.0]], [[True, True]])
    assert choose_side(now, before, 0) == NEGATIVE
    # E_n: e = -2 < e' = -1, so "positive if e > e'" gives negative, and E_n takes the opposite: +1
    assert rotation_direction(NEGATIVE, -2.0, -1.0) == 1
    assert rotation_direction(POSITIVE, 3.0, 1.0) == 1
    assert rotation_direction(POSITIVE, 1.0, 1.0) == -1      # not greater: negative
    # a side invalid on either frame cannot be chosen
    before.valid[0, 1] = False
    assert choose_side(now, before, 0) == POSITIVE
    now.valid[0, 0] = False
    assert choose_side(now, before, 0) is None


@pytest.mark.parametrize("invalid_count", [0, 2])
def test_too_few_intersections_make_e_invalid(invalid_count):
    bones = np.zeros(invalid_count, np.int64)
    errors = bone_errors(bones, np.zeros(invalid_count, np.int64), np.ones(invalid_count), np.ones(invalid_count, bool),
                         bone_count=1, min_intersections=3)
    assert not errors.valid.any()


def _marched_every_sample(points, o, component_bits, subject, ray_search, ray_step):
    """The ray search by its definition: every sample of the ray from c, ray_step apart, up to
    ray_search each way; the change of mask value nearest c whose inside sample's outline pixel
    carries the component and which lies beyond o; placed where the ray leaves the pixel before it."""
    filled = np.pad(subject.filled, 1)
    d, found = np.zeros(len(points)), np.zeros(len(points), bool)
    steps = int(np.ceil(ray_search / ray_step))
    for i, (c, foot, bit) in enumerate(zip(points, o, component_bits)):
        reach = np.hypot(*(c - foot))
        if reach <= 1e-9:
            continue
        direction = (c - foot) / reach
        best = None
        for m in range(-steps, steps):
            a = np.floor(c + ray_step * m * direction).astype(int)
            b = np.floor(c + ray_step * (m + 1) * direction).astype(int)
            inside_a, inside_b = (0 <= q[0] < filled.shape[1] - 2 and 0 <= q[1] < filled.shape[0] - 2
                                  and filled[q[1] + 1, q[0] + 1] for q in (a, b))
            if inside_a == inside_b:
                continue
            x, y = a if inside_a else b
            middle = ray_step * m + 0.5 * ray_step
            if not subject.bits_map[y, x] & bit or middle <= -reach:
                continue
            if best is None or abs(middle) < abs(best[0]):
                best = (middle, a)
        if best is None:
            continue
        exits = [((best[1][axis] + (direction[axis] > 0)) - c[axis]) / direction[axis]
                 for axis in (0, 1) if direction[axis] != 0]
        if min(exits) > -reach:
            d[i], found[i] = min(exits), True
    return d, found


@pytest.mark.parametrize("seed", range(4))
def test_ray_search_finds_what_marching_every_sample_finds(seed):
    """The search samples only stretches of the ray near a crossing that could count; on blobby,
    noisy masks split into components it gives exactly the every-sample answer."""
    import cv2
    rng = np.random.default_rng(seed)
    mask = np.zeros((70, 110), np.uint8)
    for _ in range(4):
        cv2.ellipse(mask, (int(rng.integers(0, 110)), int(rng.integers(0, 70))), (int(rng.integers(3, 30)),
                    int(rng.integers(3, 20))), float(rng.uniform(0, 180)), 0, 360, 1, -1)
    mask = mask.astype(bool) ^ (rng.random(mask.shape) < 0.03 * (seed % 2))
    model = rng.uniform(0, (110, 70), (20, 2))
    subject = subject_contour(mask, model, rng.integers(0, 7, 20), pad=40)
    # points near the outline, most of them looking for the component of the outline there
    near = rng.integers(0, len(subject.outline), 150)
    points = subject.outline[near] + rng.uniform(-8, 8, (150, 2))
    points[:20] = rng.uniform(-20, (130, 90), (20, 2))
    angle = rng.uniform(0, 2 * np.pi, 150) if seed < 2 else rng.integers(0, 8, 150) * np.pi / 4
    o = points - rng.uniform(0.5, 25, 150)[:, None] * np.c_[np.cos(angle), np.sin(angle)]
    bits = np.where(rng.random(150) < 0.8, subject.outline_bits[near], COMPONENT_BITS[rng.integers(0, 7, 150)])
    ray_step = (0.5, 0.3)[seed % 2]
    d, found = ray_differences(points, o, bits, subject, ray_search=18.0, ray_step=ray_step)
    expected_d, expected_found = _marched_every_sample(points, o, bits, subject, 18.0, ray_step)
    assert 30 < found.sum() < 150
    assert np.array_equal(found, expected_found)
    assert np.allclose(d, expected_d, atol=1e-9)
