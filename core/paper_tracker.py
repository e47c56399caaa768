"""The paper's pose tracker (Steps 5-9): from the pose on frame f-1, find the pose on frame f that
keeps each component's contour difference as it was.

    repeat                                            (Algorithm 3)
        translate x one step to reduce the non-overlay area of the translation triangles
        repeat
            translate y one step and rotate the torso to reduce T(E)
            rotate every other component (Algorithm 1, directions by Algorithm 2)
        until T(E) cannot be reduced
    until the non-overlay area cannot be reduced

Rotations are about the subject frame's z axis through the bone's head; translations move the
whole model along the subject frame's x and y. Locked bones never rotate, joint limits hold, the
tail is left alone when `ignore_tail` (as in the paper).

Speed: the model's outline is re-extracted (rasterized, traced, snapped to edges) only at the
points `refresh` names; in between, each contour point keeps its mesh edge and position along it
and is re-skinned exactly (one matrix product). Turning a bone about subject z moves its points
by two image-space terms (Rodrigues), so many candidate angles, and many bones, are evaluated in
one batch: a bone's E with one step either way, the k-step poses of a run, the bones ahead in a
pass. The decisions are walked one step at a time over those batches, so they are the ones the
plain loop makes (docs/tracker.md, "Speed"). A bone whose error inputs have not changed since its
last failed step is not tried again (it would fail identically).
"""

from dataclasses import dataclass, field

import numpy as np

from .components import COMPONENT_NAMES, HEAD, LEGS, TAIL, TORSO
from .contour_error import (
    COMPONENT_BITS, ContourErrors, bone_errors, pick_side, ray_differences, rotation_direction,
    scalar_distance_norm, segment_feet_and_sides, subject_contour, torso_error,
)
from .errors import InputError
from .metrics import silhouette_iou
from .pose_state import PoseState
from .silhouette import bounding_box, model_contour, project, rasterize

REFRESH_POLICIES = ("frame", "iteration", "pass")


@dataclass(frozen=True)
class TrackerSettings:
    """Every constant of the tracker. Pixels are image pixels, angles degrees."""

    rotation_step_deg: float = 1.0          # one step of Algorithm 1 (about subject z, at j1)
    max_rotation_deg: float = 6.0           # total rotation of one bone within one frame
    translation_step_px: float = 2.0        # one x or y step of the root, as its image motion
    max_translation_px: float = 60.0        # total root motion per frame along each axis
    previous_weight: float = 2.0            # w of Eq. 2: a sign flip of e costs w times more
    min_intersections: int = 15             # fewer ray hits than this make an E invalid
    ray_search_px: float = 40.0             # how far each way from a contour point s is sought
    ray_step_px: float = 0.5                # sample spacing of that search
    snap_radius_px: int = 1                 # outline pixels farther from every silhouette edge are dropped
    edge_sample_px: float = 0.5             # spacing of the silhouette-edge samples used to snap
    assign_max_distance_px: float = 60.0    # subject outline farther from every model point stays unassigned
    invalid_penalty_px: float = 40.0        # T(E) cost of a torso side that loses its contour
    ignore_tail: bool = True                # the paper leaves the tail out
    max_passes: int = 4                     # Algorithm 1's "repeat until no bone rotated", bounded
    max_x_iterations: int = 10              # Algorithm 3's outer loop, bounded
    max_y_iterations: int = 4               # Algorithm 3's inner loop, bounded
    refresh: str = "frame"                  # re-extract the model outline per: frame, iteration, pass
    tie_px: float = 1e-9                    # a fall of ||D|| or T(E) smaller than this is rounding, not a reduction

    def __post_init__(self):
        if self.refresh not in REFRESH_POLICIES:
            raise InputError(f"refresh must be one of {REFRESH_POLICIES}, not {self.refresh!r}")
        if self.rotation_step_deg <= 0 or self.translation_step_px <= 0 or self.ray_step_px <= 0:
            raise InputError("tracker step sizes must be positive")


@dataclass
class TrackerState:
    """What one frame hands to the next: the pose and its contour errors (the E' of Eq. 2)."""

    basis: np.ndarray
    errors: ContourErrors


@dataclass
class FrameResult:
    basis: np.ndarray               # (J, 4, 4) Blender pose basis per bone
    errors: ContourErrors           # E_p, E_n per bone on this frame
    fit_score: float                # silhouette IoU of the model against the mask
    component_valid: np.ndarray     # (7,) bool: some bone of the component has a valid E
    counts: dict = field(default_factory=dict)   # steps, evaluations, refreshes

    @property
    def state(self):
        return TrackerState(self.basis, self.errors)


def _matrix(value):
    matrix = getattr(value, "matrix", value)
    matrix = getattr(matrix, "projection", matrix)
    return np.asarray(matrix, np.float64)


class _FrameFit:
    """One frame's working data: the pose, the model contour and the subject contour."""

    def __init__(self, model, basis, previous_errors, mask, P, subject_frame, settings, boxes=None):
        self.model, self.settings = model, settings
        self.P = _matrix(P)
        if self.P.shape != (3, 4):
            raise InputError(f"the projection must be 3x4, got {self.P.shape}")
        self.mask = np.asarray(mask, bool)
        if self.mask.ndim != 2 or not self.mask.any():
            raise InputError("the subject mask is empty")
        frame = _matrix(subject_frame)
        self.axes = frame[:3, :3] / np.linalg.norm(frame[:3, :3], axis=0)
        # rotating by a about subject z through h moves p by sin(a) z x (p - h) + (1 - cos(a)) z x (z x (p - h)):
        # in the image (homogeneous) those two terms are (p - h) @ self.spin.T
        z = self.axes[:, 2]
        self.cross = np.array([[0.0, -z[2], z[1]], [z[2], 0.0, -z[0]], [-z[1], z[0], 0.0]])   # v -> z x v
        self.spin = np.concatenate([self.P[:, :3] @ self.cross, self.P[:, :3] @ self.cross @ self.cross])  # (6, 3)
        self.state = PoseState(model, basis)
        self.previous = previous_errors
        if previous_errors is not None:   # per bone as plain numbers, for Algorithm 1's bookkeeping
            self.previous_rows = (previous_errors.e.tolist(), previous_errors.ed.tolist(),
                                  previous_errors.valid.tolist())
        count = len(model.skeleton)
        self.total_rotation = np.zeros(count)
        self.translation = np.zeros(2)
        self.dirty = np.ones(count, bool)
        self.counts = {"evaluations": 0, "batches": 0, "refreshes": 0, "rotation_steps": 0, "translation_steps": 0}
        self.step = np.radians(settings.rotation_step_deg)
        self.max_rotation = np.radians(settings.max_rotation_deg)
        locked = model.skeleton.locked.astype(bool)
        self.rotatable = (model.components >= 0) & ~locked
        skeleton = model.skeleton
        self.limited = ~skeleton.free_axes.all(axis=1) | np.isfinite(skeleton.limits).any(axis=(1, 2))
        self.pose_version = 0      # changes with every kept move; caches of pose-only values key on it
        self.costs = {}
        self.prepared = {}         # bone -> its points' image geometry, E and first step at the current pose
        self.subject = None
        self.refresh()
        self.subject = subject_contour(self.mask, self.contour_xy, model.components[self.point_bone],
                                       max_distance=settings.assign_max_distance_px, boxes=boxes,
                                       pad=2 * int(np.ceil(settings.ray_search_px)) + 4)
        self.metres_per_px = self._metres_per_pixel()

    # --- the model contour ------------------------------------------------------------------

    def refresh(self):
        """Re-extract the model's outer outline at the current pose and regroup it by bone."""
        model = self.model
        skinning = self.state.skinning_matrices()
        vertices = _skin(skinning, model.skin.joints, model.weights, model.rest_vertices)
        pixels, depth = project(self.P, vertices)
        contour = model_contour(pixels, depth, model.triangles, model.edges, model.edge_faces, model.open_edge,
                                self.mask.shape, snap_radius=self.settings.snap_radius_px,
                                edge_sample=self.settings.edge_sample_px, closed=model.closed)
        bones = model.edge_bone[contour.edge]
        keep = (bones >= 0) & (model.components[np.maximum(bones, 0)] >= 0)
        order = np.argsort(bones[keep], kind="stable")
        edge = contour.edge[keep][order]
        self.point_bone = bones[keep][order]
        self.point_t = contour.t[keep][order]
        self.contour_xy = contour.xy[keep][order]
        self._point_skin(model.edges[edge])
        self.point_bits = COMPONENT_BITS[model.components[self.point_bone]]
        self.starts = np.searchsorted(self.point_bone, np.arange(len(model.skeleton) + 1))
        self.model_mask, self.model_box = contour.mask, contour.box
        torso = np.flatnonzero(model.components == TORSO)
        self.torso = torso
        self.torso_points = np.concatenate([np.arange(self.starts[b], self.starts[b + 1]) for b in torso]) \
            if len(torso) else np.zeros(0, np.int64)
        self.dirty[:] = True
        self.prepared.clear()
        self.costs.clear()
        self.counts["refreshes"] += 1

    def _point_skin(self, ends):
        """Each contour point as a linear function of the skinning matrices: a point at t on the
        edge `ends` (n, 2) is rows (n, 4J) of weight x homogeneous rest position, so its world
        position is `skin @ flat(skinning)`; `moving` holds the part the point's own bone's
        rotation carries (the weights of its subtree's joints)."""
        model, bone_count = self.model, len(self.model.skeleton)
        count = len(ends)
        t = np.stack([1 - self.point_t, self.point_t], axis=1)                   # (n, 2)
        joints = model.skin.joints[ends]                                        # (n, 2, K)
        weight = model.weights[ends] * t[:, :, None]
        moves = model.subtree[self.point_bone[:, None, None], joints]
        rest = np.concatenate([model.rest_vertices[ends], np.ones((count, 2, 1))], axis=2)   # (n, 2, 4)
        # entry (point, joint, axis) of each weight x rest coordinate, summed by one bincount per part
        slot = ((np.arange(count)[:, None, None] * bone_count + joints)[..., None] * 4 + np.arange(4)).ravel()
        size = count * bone_count * 4
        self.point_skin = np.stack([np.bincount(slot, (share[..., None] * rest[:, :, None, :]).ravel(), size)
                                    for share in (weight, weight * moves)]).reshape(2, count, 4 * bone_count)
        self.point_moving = (weight * moves).sum(axis=(1, 2))                    # moving weight sum
        self.point_weight = weight.sum(axis=(1, 2))                              # whole weight sum

    def _flat_skinning(self):
        """(4J, 3): the skinning matrices laid out so that point_skin @ it is world positions."""
        return self.state.skinning_matrices()[:, :3, :].transpose(0, 2, 1).reshape(-1, 3)

    def _skinned(self, vertices):
        model = self.model
        return _skin(self.state.skinning_matrices(), model.skin.joints[vertices], model.weights[vertices],
                     model.rest_vertices[vertices])

    def points_of(self, bone):
        return slice(self.starts[bone], self.starts[bone + 1])

    def _image_points(self, points, moving=False):
        """Homogeneous image positions (n, 3) of contour points at the current pose and, with
        `moving`, the two image-space terms (n, 6) of rotating each point's own bone (see spin)."""
        skinning = self._flat_skinning()
        h = self.point_skin[0, points] @ (skinning @ self.P[:, :3].T) + self.P[:, 3]
        if not moving:
            return h, None
        heads = self.state.world[self.point_bone[points], :3, 3]
        spin = self.point_skin[1, points] @ (skinning @ self.spin.T)
        return h, spin - self.point_moving[points, None] * (heads @ self.spin.T)

    def _joints(self):
        """World heads and tails (2J, 3) at the current pose."""
        world = self.state.world
        heads = world[:, :3, 3]
        return np.concatenate([heads, heads + world[:, :3, 1] * self.model.skeleton.lengths[:, None]])

    def _errors(self, h, slot, slot_bones, slot_seg):
        """Eq. 1 for slots (candidate poses, or candidate x bone): h (n, 3) homogeneous image
        points, slot (n,) where each point's difference goes, slot_bones (S,) the slots' bones and
        slot_seg (S, 4, 3) the homogeneous image head and tail of each slot's bone and of its
        fallback child."""
        self.counts["batches"] += 1
        settings = self.settings
        c = h[:, :2] / h[:, 2:]
        seg = (slot_seg[..., :2] / slot_seg[..., 2:])[slot]
        o, side = segment_feet_and_sides(c, seg, (self.model.fallback_child[slot_bones] >= 0)[slot])
        bits = COMPONENT_BITS[self.model.components[slot_bones]][slot]
        d, found = ray_differences(c, o, bits, self.subject, ray_search=settings.ray_search_px,
                                   ray_step=settings.ray_step_px)
        return bone_errors(slot, side, d, found, len(slot_bones), settings.min_intersections)

    def _shifted_errors(self, points, shifts):
        """E of the bones owning `points` with the whole model moved by each world offset (C, 3)."""
        shifts = np.asarray(shifts, np.float64).reshape(-1, 3)
        count = len(shifts)
        if not len(self.point_bone[points]):
            return [ContourErrors.empty(len(self.model.skeleton)) for _ in range(count)]
        h, _ = self._image_points(points)
        image_shift = shifts @ self.P[:, :3].T                                    # (C, 3)
        moved = (h[None] + self.point_weight[points][None, :, None] * image_shift[:, None]).reshape(-1, 3)
        joints = self._joints() @ self.P[:, :3].T + self.P[:, 3]
        joints = joints[None] + image_shift[:, None]                              # (C, 2J, 3)
        bone_count = len(self.model.skeleton)
        every = np.arange(bone_count)
        child = self.model.fallback_child
        seg = joints[:, np.stack([every, every + bone_count, child, child + bone_count], axis=1)]   # (C, J, 4, 3)
        slot = (np.arange(count)[:, None] * bone_count + self.point_bone[points]).ravel()
        self.counts["evaluations"] += count
        errors = self._errors(moved, slot, np.tile(every, count), seg.reshape(-1, 4, 3))
        return [ContourErrors(*(a.reshape(count, bone_count, 2)[i] for a in (errors.e, errors.ed, errors.count,
                                                                            errors.valid)))
                for i in range(count)]

    def evaluate(self, points):
        """E_p, E_n of the bones owning `points` (a slice or index array), at the current pose."""
        return self._shifted_errors(points, np.zeros(3))[0]

    def all_errors(self):
        return self.evaluate(slice(0, len(self.point_bone)))

    # --- Algorithm 1 and 2: rotation ----------------------------------------------------------

    def _rotated_errors(self, bones, angles):
        """E of each candidate, bones[i] turned by angles[i] about subject z through its head from
        the prepared pose (its inputs are unchanged since), as rows ([e_p, e_n], [ed_p, ed_n],
        [valid_p, valid_n]) of plain numbers for Algorithm 1's bookkeeping."""
        bones = np.asarray(bones, np.int64)
        angles = np.asarray(angles, np.float64)
        if (bones == bones[0]).all():
            h, spin = self.prepared[bones[0]]["image"]
            candidate = np.repeat(np.arange(len(bones)), len(h))
            h, spin = np.tile(h, (len(bones), 1)), np.tile(spin, (len(bones), 1))
        else:
            parts = [self.prepared[b]["image"] for b in bones]
            candidate = np.repeat(np.arange(len(bones)), [len(p[0]) for p in parts])
            h = np.concatenate([p[0] for p in parts])
            spin = np.concatenate([p[1] for p in parts])
        sine, versine = np.sin(angles), 1 - np.cos(angles)
        h = h + sine[candidate, None] * spin[:, :3] + versine[candidate, None] * spin[:, 3:]
        # head and tail of the bone and of its fallback child (in its subtree), turned with it
        world, lengths = self.state.world, self.model.skeleton.lengths
        child = self.model.fallback_child[bones]
        head, child_head = world[bones, :3, 3], world[child, :3, 3]
        ends = np.stack([head, head + world[bones, :3, 1] * lengths[bones, None],
                         child_head, child_head + world[child, :3, 1] * lengths[child, None]], axis=1)
        arms = (ends - head[:, None]) @ self.spin.T                                # (C, 4, 6)
        seg = (ends @ self.P[:, :3].T + self.P[:, 3]) \
            + (sine[:, None, None] * arms[..., :3] + versine[:, None, None] * arms[..., 3:])
        self.counts["evaluations"] += len(bones)
        errors = self._errors(h, candidate, bones, seg)
        return list(zip(errors.e.tolist(), errors.ed.tolist(), errors.valid.tolist()))

    def _axis_signs(self, bones, angles):
        """For each bone turned by its angle about subject z: +1 when a further positive turn moves
        its tail to the right of j1 -> j2 in the image, -1 when to the left, 0 when seen end-on."""
        world = self.state.world[bones]
        head = world[:, :3, 3]
        arm = world[:, :3, 1] * self.model.skeleton.lengths[bones, None]
        angles = np.asarray(angles, np.float64)[:, None]
        turn = arm @ self.cross.T                                                 # z x arm
        axis = arm + np.sin(angles) * turn + (1 - np.cos(angles)) * (turn @ self.cross.T)
        P = self.P[:, :3]
        h = head @ P.T + self.P[:, 3]
        tail = axis @ P.T + h
        rate = axis @ (P @ self.cross).T                                          # P (z x axis)
        velocity = (rate[:, :2] * tail[:, 2:] - tail[:, :2] * rate[:, 2:]) / tail[:, 2:] ** 2
        direction = tail[:, :2] / tail[:, 2:] - h[:, :2] / h[:, 2:]
        dot = velocity[:, 1] * direction[:, 0] - velocity[:, 0] * direction[:, 1]   # velocity . (-dy, dx)
        scale = np.hypot(velocity[:, 0], velocity[:, 1]) * np.hypot(direction[:, 0], direction[:, 1])
        return np.where((scale == 0) | (np.abs(dot) < 1e-6 * scale), 0, np.sign(dot)).astype(int)

    def _next_angle(self, bone, errors, side, sign, total):
        """Algorithm 2's next step for the side, 0 when none may be taken (no side, seen end-on,
        or the bone's total for the frame `total` would pass the maximum)."""
        if side is None or sign == 0:
            return 0.0
        angle = rotation_direction(side, errors[0][side], self.previous_rows[0][bone][side]) * sign * self.step
        return 0.0 if abs(total + angle) > self.max_rotation + 1e-12 else angle

    def _prepare_images(self, bones):
        """The image geometry of the bones' points at the current pose, one batch for all."""
        points = self.points_of(bones[0]) if len(bones) == 1 else \
            np.concatenate([np.arange(self.starts[b], self.starts[b + 1]) for b in bones])
        h, spin = self._image_points(points, moving=True)
        offset = 0
        for bone in bones:
            size = self.starts[bone + 1] - self.starts[bone]
            self.prepared[bone] = {"image": (h[offset:offset + size], spin[offset:offset + size])}
            offset += size

    def prepare(self, bones):
        """For each bone, at the current pose: its points' image geometry, its E, the side and first
        step Algorithms 1-2 pick, and the E after that step. One batch evaluates E unturned and
        one step either way (the step is +-rotation_step, its sign known only from E)."""
        bones = [b for b in bones if b not in self.prepared]
        if not bones:
            return
        # a bone with no side valid on the previous frame, or seen end-on, takes no step whatever
        # its E: it needs no evaluation
        signs = self._axis_signs(bones, np.zeros(len(bones)))
        able = np.array([sign != 0 and any(self.previous_rows[2][b]) for b, sign in zip(bones, signs)])
        for bone in np.array(bones)[~able]:
            self.prepared[bone] = {"errors": None, "side": None, "angle": 0.0}
        bones, signs = [b for b, keep in zip(bones, able) if keep], signs[able]
        if not bones:
            return
        self._prepare_images(bones)
        rows = self._rotated_errors(np.repeat(bones, 3), np.tile([0.0, self.step, -self.step], len(bones)))
        for index, (bone, sign) in enumerate(zip(bones, signs)):
            errors, turned = rows[3 * index], {self.step: rows[3 * index + 1], -self.step: rows[3 * index + 2]}
            side = pick_side(errors[0], errors[1], [a and b for a, b in zip(errors[2], self.previous_rows[2][bone])])
            angle = self._next_angle(bone, errors, side, sign, self.total_rotation[bone])
            self.prepared[bone].update(errors=errors, side=side, angle=angle, first=turned.get(angle))

    def step_bone(self, bone):
        """Algorithm 1's inner loop for one bone; True when at least one step was kept.

        The steps are judged in runs: a run turns the bone k = 1, 2, ... steps the same way from
        one pose, its E evaluated in batches (k = 1, then 2-3, 4-7, ...), and walks them
        exactly as one step at a time would (reduction, side, Algorithm 2's direction and the
        axis sign rechecked after every step); a run ends where the direction would turn."""
        weight = self.settings.previous_weight
        self.prepare([bone])
        entry = self.prepared[bone]
        errors, side, angle = entry["errors"], entry["side"], entry["angle"]
        # the side is picked once per loop: re-picking it every step lets the two sides take
        # turns undoing each other's step, each one "reducing" its own ||D||, forever
        kept, stop = 0, False
        while not stop and side is not None and angle != 0:
            totals = [self.total_rotation[bone]]   # the bone's total after k steps, summed as they are taken
            while abs(totals[-1] + angle) <= self.max_rotation + 1e-12:
                totals.append(totals[-1] + angle)
            allowed = len(totals) - 1
            run, after = 0, [self.prepared[bone]["first"]]
            stop = True
            for k in range(1, allowed + 1):
                if k > len(after):   # the next steps, twice as many as so far (most runs are short)
                    more = np.arange(k, min(2 * k - 1, allowed) + 1)
                    after += self._rotated_errors([bone] * len(more), angle * more)
                judged = self._reduced(errors, after[k - 1], bone, side, weight)
                if judged is None:
                    break
                side, errors, run = judged, after[k - 1], k
                if k == 1:
                    signs = self._axis_signs([bone] * allowed, angle * np.arange(1, allowed + 1))
                next_angle = self._next_angle(bone, errors, side, signs[k - 1], totals[k])
                if next_angle != angle:
                    stop = next_angle == 0
                    break
            if not run:
                break
            applied = self._apply(bone, angle, run)
            kept += applied
            if applied < run:
                break
            if not stop:   # Algorithm 2 turned the direction: a new run from here
                angle = next_angle
                self._prepare_images([bone])
                self.prepared[bone]["first"] = self._rotated_errors([bone], [angle])[0]
        self.prepared.pop(bone, None)
        self.counts["rotation_steps"] += kept
        if kept:
            self.dirty |= self.model.affected[bone]
        self.dirty[bone] = False
        return kept > 0

    def _apply(self, bone, angle, steps):
        """Turn the bone `steps` steps of `angle`; a bone with joint limits goes one step at a
        time and stops before a step that breaks one. Returns the steps taken."""
        taken = 0
        if self.limited[bone]:
            while taken < steps and self.state.rotate(bone, self.axes[:, 2], angle) is not None:
                taken += 1
        elif self.state.rotate(bone, self.axes[:, 2], angle * steps) is not None:
            taken = steps
        for _ in range(taken):
            self.total_rotation[bone] += angle
        if taken:
            self.pose_version += 1
            for other in np.flatnonzero(self.model.affected[bone]):
                self.prepared.pop(other, None)
        return taken

    def _reduced(self, before, after, bone, side, weight):
        """The side whose ||D(E)|| the step reduced: the chosen one, or the other one if the
        chosen side lost its contour; None when the reduction failed (both sides invalid, or
        ||D|| did not go down). before, after: rows as _rotated_errors gives them."""
        previous_e, previous_ed, previous_valid = (rows[bone] for rows in self.previous_rows)
        for candidate in (side, 1 - side):
            if after[2][candidate] and before[2][candidate] and previous_valid[candidate]:
                old = scalar_distance_norm(before[0][candidate], before[1][candidate], previous_e[candidate],
                                           previous_ed[candidate], weight)
                new = scalar_distance_norm(after[0][candidate], after[1][candidate], previous_e[candidate],
                                           previous_ed[candidate], weight)
                return candidate if new < old - self.settings.tie_px else None
        return None

    def _tried(self, bone):
        return self.dirty[bone] and self.starts[bone + 1] > self.starts[bone]

    def _order(self, component):
        """The component's bones Algorithm 1 may turn, root-most first (ties by index)."""
        model = self.model
        bones = np.flatnonzero((model.components == component) & self.rotatable)
        return bones[np.lexsort((bones, model.depth[bones]))]

    def rotate_component(self, component, upcoming=()):
        """Algorithm 1: bones root-most first, passes until no bone rotated. upcoming: the
        components rotated next, whose first bones are evaluated ahead with this one's."""
        model = self.model
        bones = self._order(component)
        ahead = [self._order(c) for c in upcoming]
        for pass_index in range(self.settings.max_passes):
            if pass_index and self.settings.refresh == "pass":
                self.refresh()
            if not any(self._tried(b) for b in bones):
                break
            rotated = False
            for index, bone in enumerate(bones):
                if not self._tried(bone):
                    continue
                if bone not in self.prepared:
                    # with it, the later bones still to try that its move would not change, and the
                    # next one even if it would (most bones do not move); a bone that moves drops
                    # what it affects, so what is used is never stale
                    later = [b for b in bones[index + 1:] if self._tried(b)]
                    later = [b for i, b in enumerate(later) if i == 0 or not model.affected[bone, b]]
                    firsts = [next((b for b in order if self._tried(b)), None) for order in ahead]
                    self.prepare([bone] + later + [b for b in firsts if b is not None and not model.affected[bone, b]])
                rotated |= self.step_bone(bone)
            if not rotated:
                break

    # --- Algorithm 3: translation -------------------------------------------------------------

    def _metres_per_pixel(self):
        """World length of a one-pixel image motion of the root along subject x and y."""
        root = self.state.world[self.model.root_frames[0], :3, 3]
        here = project(self.P, root[None])[0][0]
        scale = []
        for axis in (0, 1):
            probe = 1e-3 * max(1.0, np.linalg.norm(root))
            moved = project(self.P, (root + probe * self.axes[:, axis])[None])[0][0]
            pixels = np.linalg.norm(moved - here)
            if not np.isfinite(pixels) or pixels <= 0:
                raise InputError("the subject frame's axes do not move the model in the image")
            scale.append(probe / pixels)
        return np.array(scale)

    def non_overlay(self):
        """Area (pixels) of the projected translation triangles outside the subject mask (beyond
        the image border counts as outside, up to the subject's padding)."""
        corners = self.model.translation_triangles.corners(self.state.world, self._skinned)
        pixels, _ = project(self.P, corners.reshape(-1, 3))
        pad = self.subject.pad
        height, width = self.mask.shape
        padded = self.subject.padded_filled.reshape(height + 2 * pad, width + 2 * pad)
        shifted = pixels.reshape(-1, 3, 2) + pad
        box = bounding_box(shifted.reshape(-1, 2), padded.shape, margin=1)
        covered = rasterize(shifted, padded.shape, box)
        x0, y0, x1, y1 = box
        return int(np.count_nonzero(covered & ~padded[y0:y1, x0:x1]))

    def non_overlay_moved(self, offsets):
        """non_overlay with the model moved by each world offset."""
        values = []
        for offset in offsets:
            undo = self.state.translate(offset)
            values.append(self.non_overlay())
            self.state.restore(undo)
        return values

    def _torso_cost(self, errors):
        return torso_error(errors, self.previous, self.torso, self.settings.previous_weight,
                           self.settings.invalid_penalty_px)

    def torso_cost(self):
        """T(E) at the current pose (kept until the pose or the model outline changes)."""
        if self.pose_version not in self.costs:
            self.costs[self.pose_version] = self._torso_cost(self.evaluate(self.torso_points))
        return self.costs[self.pose_version]

    def torso_cost_moved(self, offsets):
        """T(E) with the model moved by each world offset, in one batch."""
        return [self._torso_cost(errors) for errors in self._shifted_errors(self.torso_points, offsets)]

    def translation_step(self, axis, here, moved):
        """Try one step each way along subject `axis`; keep the better if it lowers the cost `here`.
        moved(offsets): the cost with the model moved by each world offset."""
        step_px = self.settings.translation_step_px
        limit = self.settings.max_translation_px
        signs = [sign for sign in (1.0, -1.0) if abs(self.translation[axis] + sign * step_px) <= limit + 1e-9]
        offsets = [sign * step_px * self.metres_per_px[axis] * self.axes[:, axis] for sign in signs]
        best = None
        for sign, value in zip(signs, moved(offsets) if signs else []):
            if value < here - self.settings.tie_px and (best is None or value < best[0] - self.settings.tie_px):
                best = (value, sign)
        if best is None:
            return False
        self.state.translate(best[1] * step_px * self.metres_per_px[axis] * self.axes[:, axis])
        self.translation[axis] += best[1] * step_px
        self.dirty[:] = True
        self.prepared.clear()
        self.pose_version += 1
        self.counts["translation_steps"] += 1
        return True

    def run(self):
        settings = self.settings
        others = [HEAD, *LEGS] + ([] if settings.ignore_tail else [TAIL])
        for x_iteration in range(settings.max_x_iterations):
            moved_x = self.translation_step(0, self.non_overlay(), self.non_overlay_moved)
            for y_iteration in range(settings.max_y_iterations):
                if (x_iteration or y_iteration) and settings.refresh != "frame":
                    self.refresh()
                before = self.torso_cost()
                self.translation_step(1, before, self.torso_cost_moved)
                self.rotate_component(TORSO)
                for index, component in enumerate(others):
                    self.rotate_component(component, others[index + 1:])
                if not self.torso_cost() < before - settings.tie_px:
                    break
            if not moved_x:
                break
        self.refresh()
        errors = self.all_errors()
        x0, y0, x1, y1 = self.model_box
        model_mask = np.zeros(self.mask.shape, bool)
        model_mask[y0:y1, x0:x1] = self.model_mask
        return FrameResult(self.state.basis.copy(), errors, silhouette_iou(model_mask, self.mask),
                           component_validity(errors, self.model.components), dict(self.counts))


def _skin(skinning, joints, weights, rest_vertices):
    """Linear blend skinning of (V, 3) rest vertices with normalized weights (V, K)."""
    blended = np.einsum("vk,vkij->vij", weights, skinning[joints, :3, :])
    return np.einsum("vij,vj->vi", blended[:, :, :3], rest_vertices) + blended[:, :, 3]


def component_validity(errors, components):
    """(7,) True where some bone of the component has a valid E_p or E_n."""
    valid = errors.valid.any(axis=1)
    return np.array([bool(valid[components == c].any()) for c in range(len(COMPONENT_NAMES))])


def start_tracking(model, basis, mask, P, subject_frame, settings=TrackerSettings(), boxes=None):
    """The errors of the reference pose on its own frame: the baseline the tracker keeps."""
    fit = _new_fit(model, basis, None, mask, P, subject_frame, settings, boxes)
    errors = fit.all_errors()
    return TrackerState(np.array(basis, np.float64), errors)


def _new_fit(model, basis, previous, mask, P, subject_frame, settings, boxes):
    return _FrameFit(model, basis, previous, mask, P, subject_frame, settings, boxes)


def track_frame(model, previous, mask, P, subject_frame, settings=TrackerSettings(), boxes=None):
    """One frame of the paper's tracker.

    model: TrackerModel; previous: TrackerState of frame f-1; mask: (H, W) bool subject mask of
    frame f; P: its 3x4 projection (or a FrameCamera); subject_frame: 4x4 world-from-subject
    matrix (or a SubjectFrame); boxes: optional {component: [(x0, y0, x1, y1)]} artist selections.
    """
    return _new_fit(model, previous.basis, previous.errors, mask, P, subject_frame, settings, boxes).run()


def track_sequence(model, basis, masks, projections, subject_frames, settings=TrackerSettings(), boxes=None,
                   progress=None):
    """Track from the reference pose on the first frame through the rest.

    masks, projections: per frame; subject_frames: one matrix or one per frame; boxes: optional
    per-frame list of box dicts. The first result is the reference pose itself with its errors.
    progress(i, n) is called after each frame. Returns a list of FrameResult.
    """
    masks = list(masks)
    count = len(masks)
    frames = [subject_frames] * count if np.ndim(_matrix(subject_frames)) == 2 else list(subject_frames)
    boxes = boxes or [None] * count
    state = start_tracking(model, basis, masks[0], projections[0], frames[0], settings, boxes[0])
    first = _new_fit(model, basis, state.errors, masks[0], projections[0], frames[0], settings, boxes[0])
    results = [_result_without_tracking(first, state)]
    if progress:
        progress(1, count)
    for index in range(1, count):
        result = track_frame(model, results[-1].state, masks[index], projections[index], frames[index], settings,
                             boxes[index])
        results.append(result)
        if progress:
            progress(index + 1, count)
    return results


def _result_without_tracking(fit, state):
    x0, y0, x1, y1 = fit.model_box
    model_mask = np.zeros(fit.mask.shape, bool)
    model_mask[y0:y1, x0:x1] = fit.model_mask
    return FrameResult(state.basis.copy(), state.errors, silhouette_iou(model_mask, fit.mask),
                       component_validity(state.errors, fit.model.components), dict(fit.counts))
