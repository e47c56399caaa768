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
and is re-skinned exactly, so a step costs a few small array operations on one bone's points. A
bone whose error inputs have not changed since its last failed step is not tried again (it would
fail identically), which keeps Algorithm 1's repeat-until-no-change passes cheap and exact.
"""

from dataclasses import dataclass, field

import numpy as np

from .components import COMPONENT_NAMES, HEAD, LEGS, TAIL, TORSO
from .contour_error import (
    COMPONENT_BITS, ContourErrors, bone_errors, choose_side, distance_norm, feet, ray_differences,
    rotation_direction, sides, subject_contour, torso_error,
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
        self.state = PoseState(model, basis)
        self.previous = previous_errors
        count = len(model.skeleton)
        self.total_rotation = np.zeros(count)
        self.translation = np.zeros(2)
        self.dirty = np.ones(count, bool)
        self.counts = {"evaluations": 0, "refreshes": 0, "rotation_steps": 0, "translation_steps": 0}
        self.step = np.radians(settings.rotation_step_deg)
        self.max_rotation = np.radians(settings.max_rotation_deg)
        locked = model.skeleton.locked.astype(bool)
        self.rotatable = (model.components >= 0) & ~locked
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
                                edge_sample=self.settings.edge_sample_px)
        bones = model.edge_bone[contour.edge]
        keep = (bones >= 0) & (model.components[np.maximum(bones, 0)] >= 0)
        order = np.argsort(bones[keep], kind="stable")
        edge = contour.edge[keep][order]
        self.point_bone = bones[keep][order]
        self.point_t = contour.t[keep][order]
        self.contour_xy = contour.xy[keep][order]
        ends = model.edges[edge]                                      # (n, 2)
        self.point_joints = model.skin.joints[ends]                   # (n, 2, K)
        self.point_weights = model.weights[ends]                      # (n, 2, K)
        rest = model.rest_vertices[ends]
        self.point_rest = np.concatenate([rest, np.ones(rest.shape[:2] + (1,))], axis=2)
        self.starts = np.searchsorted(self.point_bone, np.arange(len(model.skeleton) + 1))
        self.model_mask, self.model_box = contour.mask, contour.box
        torso = np.flatnonzero(model.components == TORSO)
        self.torso = torso
        self.torso_points = np.concatenate([np.arange(self.starts[b], self.starts[b + 1]) for b in torso]) \
            if len(torso) else np.zeros(0, np.int64)
        self.dirty[:] = True
        self.counts["refreshes"] += 1

    def _skinned(self, vertices):
        model = self.model
        return _skin(self.state.skinning_matrices(), model.skin.joints[vertices], model.weights[vertices],
                     model.rest_vertices[vertices])

    def points_of(self, bone):
        return slice(self.starts[bone], self.starts[bone + 1])

    def evaluate(self, points):
        """E_p, E_n of the bones owning `points` (a slice or index array), at the current pose."""
        self.counts["evaluations"] += 1
        settings, model = self.settings, self.model
        bones = self.point_bone[points]
        count = len(model.skeleton)
        if not len(bones):
            return ContourErrors.empty(count)
        skinning = self.state.skinning_matrices()
        ends = np.einsum("nek,nekij,nej->nei", self.point_weights[points],
                         skinning[self.point_joints[points], :3, :], self.point_rest[points])
        t = self.point_t[points, None]
        homogeneous = (ends[:, 0] * (1 - t) + ends[:, 1] * t) @ self.P[:, :3].T + self.P[:, 3]
        c = homogeneous[:, :2] / homogeneous[:, 2:]
        heads, tails = self._joints_2d()
        child = model.fallback_child[bones]
        o = feet(c, heads[bones], tails[bones], heads[child], tails[child], child >= 0)
        side = sides(c, heads[bones], tails[bones])
        d, found = ray_differences(c, o, COMPONENT_BITS[model.components[bones]], self.subject,
                                   ray_search=settings.ray_search_px, ray_step=settings.ray_step_px)
        return bone_errors(bones, side, d, found, count, settings.min_intersections)

    def _joints_2d(self):
        world = self.state.world
        heads = world[:, :3, 3]
        tails = heads + world[:, :3, 1] * self.model.skeleton.lengths[:, None]
        pixels, _ = project(self.P, np.concatenate([heads, tails]))
        count = len(heads)
        return pixels[:count], pixels[count:]

    def all_errors(self):
        return self.evaluate(slice(0, len(self.point_bone)))

    # --- Algorithm 1 and 2: rotation ----------------------------------------------------------

    def _axis_sign(self, bone):
        """+1 when a positive rotation about subject z moves the bone's tail to the right of
        j1 -> j2 in the image, -1 when to the left, 0 when the bone is seen end-on."""
        world = self.state.world[bone]
        head = world[:3, 3]
        axis = world[:3, 1] * self.model.skeleton.lengths[bone]
        z = self.axes[:, 2]
        velocity_3d = np.array([z[1] * axis[2] - z[2] * axis[1], z[2] * axis[0] - z[0] * axis[2],
                                z[0] * axis[1] - z[1] * axis[0]])
        P = self.P
        h = P[:, :3] @ head + P[:, 3]
        tail = P[:, :3] @ axis + h
        rate = P[:, :3] @ velocity_3d
        velocity = (rate[:2] * tail[2] - tail[:2] * rate[2]) / tail[2] ** 2
        direction = tail[:2] / tail[2] - h[:2] / h[2]
        dot = velocity[1] * direction[0] - velocity[0] * direction[1]   # velocity . (-dy, dx)
        scale = np.hypot(*velocity) * np.hypot(*direction)
        return 0 if scale == 0 or abs(dot) < 1e-6 * scale else (1 if dot > 0 else -1)

    def step_bone(self, bone, errors=None):
        """Algorithm 1's inner loop for one bone; True when at least one step was kept.
        `errors`: the bone's current E if already known."""
        previous, weight = self.previous, self.settings.previous_weight
        points = self.points_of(bone)
        if errors is None:
            errors = self.evaluate(points)
        # the side is picked once per loop: re-picking it every step lets the two sides take
        # turns undoing each other's step, each one "reducing" its own ||D||, forever
        side = choose_side(errors, previous, bone)
        kept = 0
        while side is not None:
            sign = self._axis_sign(bone)
            if sign == 0:
                break
            angle = rotation_direction(side, errors.e[bone, side], previous.e[bone, side]) * sign * self.step
            if abs(self.total_rotation[bone] + angle) > self.max_rotation + 1e-12:
                break
            undo = self.state.rotate(bone, self.axes[:, 2], angle)
            if undo is None:  # a joint limit
                break
            after = self.evaluate(points)
            judged = self._reduced(errors, after, bone, side, weight)
            if judged is None:
                self.state.restore(undo)
                break
            side, errors = judged, after
            self.total_rotation[bone] += angle
            kept += 1
        self.counts["rotation_steps"] += kept
        if kept:
            self.dirty |= self.model.affected[bone]
        self.dirty[bone] = False
        return kept > 0

    def _reduced(self, before, after, bone, side, weight):
        """The side whose ||D(E)|| the step reduced: the chosen one, or the other one if the
        chosen side lost its contour; None when the reduction failed (both sides invalid, or
        ||D|| did not go down)."""
        previous = self.previous
        for candidate in (side, 1 - side):
            if after.valid[bone, candidate] and before.valid[bone, candidate] and previous.valid[bone, candidate]:
                old = distance_norm(before.e[bone, candidate], before.ed[bone, candidate],
                                    previous.e[bone, candidate], previous.ed[bone, candidate], weight)
                new = distance_norm(after.e[bone, candidate], after.ed[bone, candidate],
                                    previous.e[bone, candidate], previous.ed[bone, candidate], weight)
                return candidate if new < old else None
        return None

    def rotate_component(self, component):
        """Algorithm 1: bones root-most first, passes until no bone rotated."""
        model = self.model
        bones = np.flatnonzero((model.components == component) & self.rotatable)
        bones = bones[np.lexsort((bones, model.depth[bones]))]
        for pass_index in range(self.settings.max_passes):
            if pass_index and self.settings.refresh == "pass":
                self.refresh()
            tried = [b for b in bones if self.dirty[b] and self.starts[b + 1] > self.starts[b]]
            if not tried:
                break
            # one batched evaluation gives every tried bone its starting E (per-point work and
            # per-bone sums are the same as one bone at a time); a bone moved since is re-evaluated
            batch = self.evaluate(np.concatenate([np.arange(self.starts[b], self.starts[b + 1]) for b in tried]))
            fresh = np.zeros(len(model.skeleton), bool)
            fresh[tried] = True
            rotated = False
            for bone in bones:
                if not (self.dirty[bone] and self.starts[bone + 1] > self.starts[bone]):
                    continue
                moved = self.step_bone(bone, batch if fresh[bone] else None)
                if moved:
                    fresh &= ~model.affected[bone]
                rotated |= moved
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

    def torso_cost(self):
        errors = self.evaluate(self.torso_points)
        return torso_error(errors, self.previous, self.torso, self.settings.previous_weight,
                           self.settings.invalid_penalty_px)

    def translation_step(self, axis, cost):
        """Try one step each way along subject `axis`; keep the better if it lowers `cost`."""
        step_px = self.settings.translation_step_px
        limit = self.settings.max_translation_px
        here = cost()
        best = None
        for sign in (1.0, -1.0):
            if abs(self.translation[axis] + sign * step_px) > limit + 1e-9:
                continue
            undo = self.state.translate(sign * step_px * self.metres_per_px[axis] * self.axes[:, axis])
            value = cost()
            self.state.restore(undo)
            if value < here and (best is None or value < best[0]):
                best = (value, sign)
        if best is None:
            return False
        self.state.translate(best[1] * step_px * self.metres_per_px[axis] * self.axes[:, axis])
        self.translation[axis] += best[1] * step_px
        self.dirty[:] = True
        self.counts["translation_steps"] += 1
        return True

    def run(self):
        settings = self.settings
        others = [HEAD, *LEGS] + ([] if settings.ignore_tail else [TAIL])
        for x_iteration in range(settings.max_x_iterations):
            moved_x = self.translation_step(0, self.non_overlay)
            for y_iteration in range(settings.max_y_iterations):
                if (x_iteration or y_iteration) and settings.refresh != "frame":
                    self.refresh()
                before = self.torso_cost()
                self.translation_step(1, self.torso_cost)
                self.rotate_component(TORSO)
                for component in others:
                    self.rotate_component(component)
                if not self.torso_cost() < before:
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
