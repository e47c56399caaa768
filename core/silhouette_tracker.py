"""A second tracker: all joints of a frame fitted together to the subject's silhouette.

Where the paper's tracker steps one bone at a time to keep contour differences as they were,
this one solves for every free bone's rotation about the subject frame's z axis and the root's
x/y translation at once, by Levenberg-Marquardt on

    E = mean_c rho(sdf(c)) + w_s * mean_s rho(|c*(s) - s|) + 1/2 sum_i (x_i / sigma_i)^2

c: the model's outline points (snapped onto mesh edges, moved exactly by skinning); sdf: the
subject mask's signed distance to its outline; s: samples of the subject's outline, c*(s) the
model outline point nearest s; rho: Huber, residuals beyond `outlier_px` dropped (occluders,
segmentation blobs); x: the frame's motion away from a constant-velocity prediction (the
temporal prior: smooth, yet without lag, since the prior is centred on the predicted motion
rather than on the previous pose). Jacobians are analytic (core.joint_increment).

Hard constraints: locked bones are no freedoms at all; a step that breaks a joint limit is
halved for the offending bones until it holds (or dropped, and the bone held for the rest of
the solve). Legs of a left/right pair that overlap in the image are re-fitted from the swapped
hypothesis (their joint angles exchanged) and the better fit is kept; how close the two came
lowers the frame's confidence; when it was close, the losing labelling is tracked alongside for
a few frames (a two-hypothesis beam) and takes over if it fits them better. A subject region
the model leaves uncovered (a leg stepping out while the model's leg stayed with its partner)
is offered to the nearest pair's legs: each is turned into it and refitted, kept when it fits
better (these tests: core.pose_hypotheses). A leg without outline points (hidden) while its
partner has some is held towards the partner's joint angles. The whole body also turns in the plane about
the root (tilt, about subject z: sitting up, rearing) when the rig's root bone carries no skin
and so is no freedom of its own. Out of the plane: root yaw (about subject y, on by default),
root depth (along subject z, held near the Subject Plane; on) and leg abduction (about
subject x; off); the tail is tracked unless `track_tail` is off. Before the fit, the whole body
is shifted to where its silhouette overlaps the mask best (fast subjects); joint pins, when the
artist gives them, are soft residuals. Each frame also offers each leg pair's other labelling,
refitted, for the relabelling over the whole run that TrackRun does when a run ends
(core.leg_labels).

Same entry points as core.paper_tracker: start_tracking(...) -> state, track_frame(...) ->
result with .basis, .fit_score, .component_valid, .state, plus .confidence and .flagged.
The fit runs at `scale` of the image resolution (the fields and outlines are small there).
"""

from dataclasses import dataclass, field, replace
from typing import NamedTuple

import cv2
import numpy as np

from .components import COMPONENT_NAMES, LEFT_FORELEG, LEFT_HIND_LEG, RIGHT_FORELEG, RIGHT_HIND_LEG, TAIL
from .errors import InputError
from .fit import silhouette_triangles
from .joint_increment import (FreedomAxes, Freedoms, LimitTest, SkinnedPoints, apply_increment, axis_generators,
                              point_jacobian, row_axes, turned_bases)
from .metrics import silhouette_iou
from .pose_hypotheses import (LEG_PAIRS, exchanged_in_image, pinned_pair, reach_uncovered, swap_tests, swapped_increment,
                              turned_round)
from .silhouette import bounding_box, model_contour, project, rasterize
from .skeleton import forward_kinematics
from .subject_field import subject_field


@dataclass(frozen=True)
class SilhouetteTrackerSettings:
    """Every constant of the tracker. Pixels are working pixels (image pixels x `scale`)."""

    scale: float = 0.5                  # resolution the fit works at
    iterations: int = 8                 # Levenberg-Marquardt evaluations per frame
    tolerance: float = 1e-3             # stop when an accepted step gains less than this share
    robust_px: float = 2.0              # Huber scale of the contour residuals
    outlier_px: float = 40.0            # residuals beyond this are dropped
    subject_weight: float = 1.5         # subject-to-model term against model-to-subject
    outline_step: int = 3               # every n-th subject outline pixel is sampled
    contour_stride: int = 3             # every n-th model outline point is fitted
    refresh_every: int = 4              # steps between re-extractions of the model outline
    prior_deg: float = 20.0             # sigma of a bone's rotation away from the prediction
    prior_px: float = 6.0               # sigma of the root's motion away from the prediction
    velocity_share: float = 0.7         # share of the last frame's motion predicted again
    damping: float = 1e-2               # initial Levenberg-Marquardt lambda
    max_step_deg: float = 25.0          # largest rotation of one bone in one step
    track_tail: bool = True             # the paper leaves the tail out; here it is tracked
    root_yaw: bool = True               # out of plane: turn about subject y
    prior_yaw_deg: float = 20.0         # sigma of the root's yaw away from the prediction
    root_tilt: bool = True              # in the plane: the whole body turns about subject z (when no bone can)
    root_depth: bool = True             # out of plane: move along subject z (nearer or farther)
    prior_depth: float = 0.05           # sigma of that move, as a share of the distance to the camera
    plane_depth: float = 0.2            # sigma of the body's distance from the Subject Plane, same unit
    leg_abduction: bool = False         # out of plane: legs swing about subject x
    pin_weight: float = 2.0             # artist pins (bone ends at pixels) against the contour terms
    register_px: float = 40.0           # search radius of the whole-body shift before the fit (0: off)
    register_gain: float = 0.02         # IoU the shift must gain to be taken
    hidden_leg_deg: float = 15.0        # sigma holding a leg without outline points to its partner's angles (0: off)
    turn_test_iou: float = 0.75         # below this IoU the body turned half round is tested (0: off)
    turn_with_body: bool = True         # bones and tilt turn about the body's axes (the plane's turned by its heading)
    swap_test: bool = True              # refit overlapping leg pairs from the swapped hypothesis
    swap_overlap_px: float = 4.0        # legs closer than this in the image overlap
    swap_margin: float = 0.05           # the swap wins only if it costs this share less
    swap_iterations: int = 2
    swap_lower: bool = True             # also swap only the bones below each leg's top (the legs crossed below it)
    reach_share: float = 0.01           # an uncovered subject region of this share of the mask re-seeds a leg into it (0: off)
    reach_erode_px: int = 1             # slivers this thin along the outline are not regions
    reach_iterations: int = 8           # refit steps of a leg turned into an uncovered region (its knee and hock need them)
    beam_frames: int = 4                # a close swap test's runner-up is tracked alongside for this many frames (0: off)
    beam_share: float = 0.2             # ... when its data cost came within this share of the winner's
    prune_after: int = 2                # a hypothesis (turned round, a leg reached out) still costing ...
    prune_share: float = 0.25           # ... this share more than the best after these steps is dropped (0: never)
    min_confidence: float = 0.5         # frames below are flagged
    relabel_iterations: int = 2         # refit steps of each frame's other leg labellings, for the run's relabelling (0: off)
    relabel_data_weight: float = 8.0    # the relabelling's weight on the other labelling's extra silhouette cost,
    relabel_switch_cost: float = 0.5    # ... its cost of each change of labelling,
    relabel_largest: float = 16.0       # ... and the most one frame's motion term counts (core.leg_labels)
    relabel_gait_weight: float = 1.0    # ... and its term for the fore and hind pairs' phase relation in a gait (0: off)

    def __post_init__(self):
        if not 0 < self.scale <= 1:
            raise InputError("the tracker scale must be in (0, 1]")
        if self.iterations < 1 or self.prior_deg <= 0 or self.prior_px <= 0:
            raise InputError("the tracker needs at least one iteration and positive prior widths")


@dataclass
class SilhouetteState:
    """What one frame hands to the next: the pose and the motion of the last frame."""

    basis: np.ndarray
    velocity: np.ndarray      # (N,) last frame's increment in the freedoms' layout
    side_on: np.ndarray = None  # (3, 3) the root's world rotation when the body stood side-on in the plane
    beam: tuple = None        # (state of the other labelling, its summed cost, this track's, frames since the branch)
    pinned: frozenset = frozenset()  # (bone, end) of the frame's joint pins


@dataclass
class SilhouetteResult:
    basis: np.ndarray              # (J, 4, 4) Blender pose basis
    errors: np.ndarray             # (7,) mean |contour residual| per component, working px (NaN: none)
    fit_score: float               # silhouette IoU against the mask (at the working scale)
    component_valid: np.ndarray    # (7,) bool: the component has outline points fitting the subject
    counts: dict = field(default_factory=dict)
    confidence: float = 1.0        # 0..1 from IoU, residual and swap ambiguity
    flagged: bool = False          # confidence below settings.min_confidence
    swapped: tuple = ()            # leg pairs whose swapped hypothesis won
    velocity: np.ndarray = None
    side_on: np.ndarray = None
    cost: float = 0.0              # the fit's data cost
    beam: tuple = None             # see SilhouetteState.beam
    runner_up: tuple = None        # (state, data cost) of the swap test's closest losing labelling, within beam_share
    switched: bool = False         # the beam's other labelling took over on this frame
    alternatives: tuple = None     # per leg pair its OtherLabelling, or None (other_labellings)
    pinned: frozenset = frozenset()  # see SilhouetteState.pinned

    @property
    def state(self):
        return SilhouetteState(self.basis, self.velocity, self.side_on, self.beam, self.pinned)


def freedoms_of(model, settings):
    """The free rotations: every non-locked bone of a component about subject z (the tail only
    when tracked), plus the legs' top bones about subject x when abduction is on."""
    locked = model.skeleton.locked.astype(bool)
    free = (model.components >= 0) & ~locked
    if not settings.track_tail:
        free &= model.components != TAIL
    bones = np.flatnonzero(free)
    axes = np.full(len(bones), 2)
    if settings.leg_abduction:
        tops = []
        for component in (LEFT_FORELEG, RIGHT_FORELEG, LEFT_HIND_LEG, RIGHT_HIND_LEG):
            members = np.flatnonzero((model.components == component) & ~locked)
            if len(members):
                tops.append(members[np.argmin(model.depth[members])])
        bones = np.concatenate([bones, tops]).astype(np.int64)
        axes = np.concatenate([axes, np.zeros(len(tops), np.int64)])
    # a rig whose root bone carries skin already turns the body in the plane through that bone
    root_turns = np.any((bones == model.root_frames[0]) & (axes == 2))
    return Freedoms(bones, axes, True, settings.root_yaw, settings.root_depth, settings.root_tilt and not root_turns)


def _matrix(value):
    matrix = getattr(value, "matrix", value)
    matrix = getattr(matrix, "projection", matrix)
    return np.asarray(matrix, np.float64)


def _huber_cost(r, k):
    """Huber cost (scale k) of residuals r."""
    a = np.abs(r)
    return float(np.where(a <= k, 0.5 * r * r, k * (a - 0.5 * k)).sum())


def _huber_normal_equations(r, rows, k):
    """Gauss-Newton normal equations (H, g) of the Huber cost of residuals r for their
    derivative rows, the weights fixed at the current residuals (IRLS)."""
    a = np.abs(r)
    w = np.where(a <= k, 1.0, k / np.maximum(a, 1e-12))
    weighted = rows.T * w
    return weighted @ rows, weighted @ r


class _OutlinePoints:
    """Model outline points as positions on mesh edges, with their skin influences: fixed while
    the outline is re-used, so taken once per extraction."""

    def __init__(self, fit, edge, t, bones):
        model = fit.model
        self.edge, self.t, self.bones = edge, t, bones
        self.component = model.components[bones]
        self.tracked = fit.tracked_component[self.component]
        # row gathers by ndarray.take (fancy indexing of rows is several times slower)
        ends = model.edges.take(edge, axis=0)                           # (n, 2)
        influences = 2 * model.skin.joints.shape[1]                     # 2K (an outline out of view has n = 0)
        self.joints = model.skin.joints.take(ends, axis=0).reshape(len(edge), influences)
        share = np.stack([1 - t, t], axis=1)[:, :, None]
        self.coefficients = (model.weights.take(ends, axis=0) * share).reshape(len(edge), influences)
        self.rest = np.repeat(model.rest_vertices.take(ends, axis=0), model.skin.joints.shape[1], axis=1)   # (n, 2K, 3)
        self.skinned = SkinnedPoints(model, fit.freedoms, self.joints, self.coefficients)


class _Linearization:
    """Residuals and normal equations of the data term at one pose. The normal equations (and
    the Jacobian under them) are made when first asked for: a rejected trial step, a solve's
    last step and a hypothesis's final outline need only the cost, and they are half the
    evaluations."""

    def __init__(self, fit, basis, world, outline_of=None):
        """outline_of: an earlier linearization whose outline points (mesh edge and position on
        it) are re-used, moved by skinning, instead of re-extracting the outline."""
        self.basis, self.world = basis, world
        model, settings, field_ = fit.model, fit.settings, fit.field
        skinning = world @ model.inverse_rest
        # each point's influences' (3, 4) rows are gathered (ndarray.take) from one contiguous (J, 12) array
        rows = np.ascontiguousarray(skinning[:, :3, :]).reshape(len(skinning), 12)
        if outline_of is None:
            blended = np.einsum("vk,vki->vi", model.weights, rows.take(model.skin.joints, axis=0)).reshape(-1, 3, 4)
            vertices = np.einsum("vij,vj->vi", blended[:, :, :3], model.rest_vertices) + blended[:, :, 3]
            pixels, depth = project(fit.P, vertices)
            contour = model_contour(pixels, depth, model.triangles, model.edges, model.edge_faces,
                                    model.open_edge, field_.mask.shape, snap_radius=1, edge_sample=0.5,
                                    closed=model.closed)
            self.model_mask, self.box = contour.mask, contour.box
            bones = model.edge_bone[contour.edge]
            keep = bones >= 0
            keep[keep] = model.components[bones[keep]] >= 0
            keep[np.arange(len(keep)) % settings.contour_stride != 0] = False
            self.outline = _OutlinePoints(fit, contour.edge[keep], contour.t[keep], bones[keep])
        else:
            self.model_mask, self.box = None, None
            self.outline = outline_of.outline
        outline = self.outline
        self.component, self.tracked = outline.component, outline.tracked
        joints = outline.joints
        influence = rows.take(joints, axis=0).reshape(joints.shape + (3, 4))
        moved = np.einsum("nmij,nmj->nmi", influence[..., :3], outline.rest) + influence[..., 3]
        points = moved * outline.coefficients[:, :, None]
        position = points.sum(axis=1)
        self.xy, _ = project(fit.P, position)
        self._fit, self._points, self._position = fit, points, position
        self._normal_equations = None
        self._residuals(fit)

    def _residuals(self, fit):
        settings = fit.settings
        sdf, self._grad = fit.field.sample(self.xy)
        r_m = sdf.astype(np.float64)
        use_m = self.tracked & (np.abs(r_m) <= settings.outlier_px)
        outline = fit.field.outline
        if len(self.xy) and len(outline):
            # sums of two squares written out (the same as .sum(axis=1) and np.linalg.norm's)
            x, y = self.xy[:, 0], self.xy[:, 1]
            d2 = (x * x + y * y)[None] - 2.0 * outline @ self.xy.T
            nearest = np.argmin(d2, axis=1)
            offset = self.xy.take(nearest, axis=0) - outline               # (m, 2)
            r_s = np.sqrt(offset[:, 0] * offset[:, 0] + offset[:, 1] * offset[:, 1])
            use_s = self.tracked[nearest] & (r_s <= settings.outlier_px)
            self._direction = offset / np.maximum(r_s, 1e-9)[:, None]
        else:
            r_s, use_s, nearest = np.zeros(0), np.zeros(0, bool), np.zeros(0, int)
            self._direction = np.zeros((0, 2))
        self.r_m, self.use_m, self.r_s, self.use_s, self.nearest = r_m, use_m, r_s, use_s, nearest
        n_m, n_s = max(np.count_nonzero(use_m), 1), max(np.count_nonzero(use_s), 1)
        self._weights = [1.0 / n_m, settings.subject_weight / n_s]
        self._pins = self._pin_residuals(fit) if fit.pins is not None else None
        residuals = [r_m[use_m], r_s[use_s]]
        if self._pins is not None:
            residuals.append(self._pins)
            self._weights.append(settings.pin_weight / max(len(self._pins), 1))
        cost = 0.0
        for r, weight in zip(residuals, self._weights):
            cost = cost + weight * _huber_cost(r, settings.robust_px)
        # a pose with no outline point in the frame cannot be scored, and must lose to any that can
        self.cost = cost if len(self.xy) else np.inf
        self.inliers = np.count_nonzero(use_m) + np.count_nonzero(use_s)

    def normal_equations(self):
        """(H, g) of the data term, made on first use."""
        if self._normal_equations is None:
            fit, k = self._fit, self._fit.settings.robust_px
            jx, jy = self.outline.skinned.image_rates(self.world, fit.axes_at(self.world), self._points, fit.P,
                                                      self._position)
            # the residuals' rows: each used point's two image rates weighed by the field's
            # gradient (model points) or the offset's direction (subject samples)
            grad, near = self._grad.compress(self.use_m, axis=0), self.nearest[self.use_s]
            rows_m = (grad[:, 0, None] * jx.compress(self.use_m, axis=0)
                      + grad[:, 1, None] * jy.compress(self.use_m, axis=0))
            direction = self._direction.compress(self.use_s, axis=0)
            rows_s = direction[:, 0, None] * jx.take(near, axis=0) + direction[:, 1, None] * jy.take(near, axis=0)
            terms = [(self.r_m[self.use_m], rows_m), (self.r_s[self.use_s], rows_s)]
            if self._pins is not None:
                terms.append((self._pins, self._pin_rows(fit)))
            H, g = 0.0, 0.0
            for (r, rows), weight in zip(terms, self._weights):
                term_H, term_g = _huber_normal_equations(r, rows, k)
                H, g = H + weight * term_H, g + weight * term_g
            self._normal_equations = H, g
        return self._normal_equations

    def _pin_ends(self, fit):
        """(p, 3) world positions of the pinned bone ends."""
        bones, tails, _ = fit.pins
        heads = self.world[bones, :3, 3]
        return heads + tails[:, None] * self.world[bones, :3, 1] * fit.model.skeleton.lengths[bones, None]

    def _pin_residuals(self, fit):
        """(2p,) pixel offsets of the pinned bone ends from their targets."""
        xy, _ = project(fit.P, self._pin_ends(fit))
        return (xy - fit.pins[2]).ravel()

    def _pin_rows(self, fit):
        """(2p, N) derivative rows of the pin residuals (made with the normal equations only): a
        head moves with its bone's frame, a tail too, so each is a point skinned to one bone."""
        bones = fit.pins[0]
        jacobian = point_jacobian(fit.model, self.world, fit.freedoms, fit.axes_at(self.world),
                                  self._pin_ends(fit)[:, None], bones[:, None], np.ones((len(bones), 1)), fit.P)
        return jacobian.reshape(-1, fit.freedoms.size)

    def mean_residual(self):
        values = np.concatenate([np.abs(self.r_m[self.use_m]), self.r_s[self.use_s]])
        return float(values.mean()) if len(values) else float("inf")

    def component_errors(self):
        errors = np.full(len(COMPONENT_NAMES), np.nan)
        valid = np.zeros(len(COMPONENT_NAMES), bool)
        for c in range(len(COMPONENT_NAMES)):
            chosen = self.use_m & (self.component == c)
            if np.count_nonzero(chosen) >= 3:
                errors[c] = float(np.abs(self.r_m[chosen]).mean())
                valid[c] = True
        return errors, valid

    def iou(self, fit):
        full = np.zeros(fit.field.mask.shape, bool)
        x0, y0, x1, y1 = self.box
        full[y0:y1, x0:x1] = self.model_mask
        return silhouette_iou(full, fit.field.mask)


class _FrameFit:
    def __init__(self, model, mask, P, subject_frame, settings, pins=None, side_on=None, field=None):
        """side_on: the root's world rotation (3, 3) when the body stood side-on in the Subject
        Plane (None: the bones turn about the plane's own axes). field: the mask's SubjectField
        at the settings' scale, when the caller has it (the beam's two tracks share one)."""
        self.model, self.settings = model, settings
        P = _matrix(P)
        if P.shape != (3, 4):
            raise InputError(f"the projection must be 3x4, got {P.shape}")
        self.field = subject_field(mask, settings.scale, settings.outline_step) if field is None else field
        self.P = np.diag([settings.scale, settings.scale, 1.0]) @ P
        frame = _matrix(subject_frame)
        self.plane_axes = frame[:3, :3] / np.linalg.norm(frame[:3, :3], axis=0)
        self._handedness = np.sign(np.linalg.det(self.plane_axes))
        self.side_on = side_on
        self.origin = frame[:3, 3]
        self.freedoms = freedoms_of(model, settings)
        tracked = np.ones(len(COMPONENT_NAMES), bool)
        tracked[TAIL] = settings.track_tail
        self.tracked_component = tracked
        self.counts = {"evaluations": 0, "accepted": 0, "swap_tests": 0}
        self.pins = _pin_arrays(pins, settings.scale)
        self._axes_seen = []    # (world, FreedomAxes) of the last poses asked about

    def axes_at(self, world):
        """The freedoms' axes at a pose: the body's follow the root's heading since side-on.
        The last few poses' axes are kept (by the pose's world array itself), as a solve asks
        for them at one pose for its Jacobian and again for its step."""
        if self.side_on is None:
            return FreedomAxes(self.plane_axes, self.plane_axes)
        for seen, axes in self._axes_seen:
            if seen is world:
                return axes
        axes = FreedomAxes.heading(self.plane_axes, root_rotation(self.model, world) @ self.side_on.T,
                                   self._handedness)
        self._axes_seen = [(world, axes)] + self._axes_seen[:3]
        return axes

    def world_of(self, basis):
        return forward_kinematics(self.model.skeleton, basis, root=self.model.armature_matrix)

    def linearize(self, basis, world, outline_of=None):
        self.counts["evaluations"] += 1
        if outline_of is None:
            self.counts["outlines"] = self.counts.get("outlines", 0) + 1
        return _Linearization(self, basis, world, outline_of)

    def model_mask(self, world):
        """The model's silhouette at the working scale, cropped to its box, and the box."""
        triangles = silhouette_triangles(self.model, world, self.P)
        box = bounding_box(triangles.reshape(-1, 2), self.field.mask.shape, margin=1)
        return rasterize(triangles, self.field.mask.shape, box), box

    def prior(self, world):
        """The temporal prior as (N,) inverse variances and (N,) centres of the frame's increment:
        each freedom is held near the prediction (centre 0; radians for rotations, metres for the
        root's translation), and the depth also near the Subject Plane, so that moving towards the
        camera follows a subject that does while a subject walking in the plane does not drift."""
        f, settings = self.freedoms, self.settings
        sigma = np.full(f.size, np.radians(settings.prior_deg))
        centre = np.zeros(f.size)
        if f.translate:
            root, rates = self.root_image_rates(world)
            sigma[len(f.bones):len(f.bones) + 2] = settings.prior_px / np.maximum(np.linalg.norm(rates, axis=0), 1e-6)
            if f.depth:
                camera = -np.linalg.solve(self.P[:, :3], self.P[:, 3])
                distance = float(np.linalg.norm(root - camera))
                row = len(f.bones) + 2
                sigma[row] = settings.prior_depth * distance
        if f.yaw:
            sigma[-1] = np.radians(settings.prior_yaw_deg)     # yaw is the last freedom; tilt keeps prior_deg
        inverse_var = 1.0 / sigma ** 2
        if f.translate and f.depth:
            # two quadratics on the depth step t: (t / sigma)^2 + ((offset + t) / anchor)^2
            offset = float((root - self.origin) @ self.plane_axes[:, 2])
            anchor = 1.0 / (settings.plane_depth * distance) ** 2
            centre[row] = -offset * anchor / (inverse_var[row] + anchor)
            inverse_var[row] += anchor
        return inverse_var, centre

    def hidden_leg_prior(self, world, current, inverse_var, centre):
        """The prior with a leg that has no outline points while its partner has some held
        towards the partner's joint angles (`hidden_leg_deg`). A far leg the silhouette does not
        show is most often behind its partner; left free it drifts with the prior, or folds into
        the body where no contour term reaches it, and the subject's leg it should cover is
        pulled at by the wrong parts."""
        used = np.bincount(current.component[current.use_m], minlength=len(COMPONENT_NAMES))
        rows = self.freedoms.bones
        anchor = np.zeros(self.freedoms.size)
        target = np.zeros(self.freedoms.size)
        for pair in LEG_PAIRS:
            hidden = [leg for leg, partner in (pair, pair[::-1]) if used[leg] < 3 <= used[partner]]
            if not hidden:
                continue
            delta = swapped_increment(self.model, world, self.freedoms, self.axes_at(world), pair)
            for leg in hidden:
                chosen = np.zeros(self.freedoms.size, bool)
                chosen[:len(rows)] = (self.model.components[rows] == leg) & (self.freedoms.axes == 2)
                target[chosen] = delta[chosen]
                anchor[chosen] = 1.0 / np.radians(self.settings.hidden_leg_deg) ** 2
                self.counts["hidden_legs"] = self.counts.get("hidden_legs", 0) + 1
        if not anchor.any():
            return inverse_var, centre
        combined = inverse_var + anchor
        return combined, (inverse_var * centre + anchor * target) / combined

    def root_image_rates(self, world):
        """The root's position and (2, 2) image motion in working pixels per metre of root
        translation along subject x (column 0) and y (column 1), by a millimetre's difference."""
        root = world[self.model.root_frames[0], :3, 3]
        here, _ = project(self.P, root[None])
        columns = [project(self.P, (root + 1e-3 * self.plane_axes[:, k])[None])[0][0] - here[0] for k in (0, 1)]
        return root, np.column_stack(columns) / 1e-3

    def shift_increment(self, world, shift):
        """The increment moving the root along subject x and y so its image moves by `shift`."""
        delta = np.zeros(self.freedoms.size)
        _, rates = self.root_image_rates(world)
        start = len(self.freedoms.bones)
        delta[start:start + 2] = np.linalg.lstsq(rates, np.asarray(shift), rcond=None)[0]
        return delta

    def step_with_limits(self, basis, world, delta, limits):
        """The pose after `delta`, its rotations halved (up to four times, then dropped) for the
        bones whose joint limits they would break; limits are tested on the bones' own bases,
        so the kinematics run once."""
        delta = delta.copy()
        rows = np.flatnonzero(delta[:len(self.freedoms.bones)])
        rotated = basis.copy()
        axes = self.axes_at(world)
        if len(rows):
            # the whole step first; the bones it breaks a limit of get it and its halvings tested
            # (all at once), and each of their rows takes the largest that holds
            bones = self.freedoms.bones[rows]
            generators = axis_generators(world, bones, row_axes(self.freedoms, rows, axes))
            turned, holds = self._turned_within_limits(basis, world, rows, delta[rows][None], axes, limits, generators)
            rotated[bones[holds[0]]] = turned[0, holds[0]]
            # a bone with two rows is tested whole
            broken = ~holds[0] if self.freedoms.distinct else np.isin(bones, bones[~holds[0]])
            if broken.any():
                rows, generators = rows[broken], tuple(g[broken] for g in generators)
                # the halvings (the whole step, level 0, is known to break: it is not turned again)
                steps = delta[rows] * 0.5 ** np.arange(1, 5)[:, None]                  # (4, rows)
                turned, holds = self._turned_within_limits(basis, world, rows, steps, axes, limits, generators)
                level, column = holds.argmax(axis=0), np.arange(len(rows))
                kept = holds[level, column]
                delta[rows] = np.where(kept, steps[level, column], 0.0)
                rotated[self.freedoms.bones[rows[kept]]] = turned[level[kept], column[kept]]
        trial_basis, trial_world = apply_increment(self.model, basis, world, self.freedoms, delta, axes, rotated)
        return trial_basis, trial_world, delta

    def _turned_within_limits(self, basis, world, rows, steps, axes, limits, generators):
        """The bases of the rotation `rows` turned by `steps` (levels, rows), their locked
        angles held, and whether each holds its limits (levels, rows); generators: the rows'
        axis_generators."""
        bones = self.freedoms.bones[rows]
        turned = limits.held(turned_bases(basis, world, self.freedoms, rows, steps, axes, generators), bones)
        tested = np.broadcast_to(bones, steps.shape).ravel()
        return turned, ~limits.violations(turned.reshape(-1, 4, 4), tested).reshape(steps.shape)

    def refit(self, basis, world, delta, iterations=None, rival=None):
        """A hypothesis: `delta` applied to the pose (basis, world) within the joint limits,
        refitted for `iterations` steps (default `swap_iterations`) on its own outline. Returns it
        and its total increment (the applied step not included: a hypothesis's jump is not
        carried on as motion). rival: the data cost it must come near (see `solve`)."""
        basis, world, _ = self.step_with_limits(basis, world, delta, LimitTest(self.model, basis))
        return self.solve(basis, world, iterations or self.settings.swap_iterations, final_outline=False, rival=rival)

    def with_outline(self, linearization):
        """The linearization with a fresh outline (its silhouette), re-extracted if it has none."""
        if linearization.model_mask is not None:
            return linearization
        return self.linearize(linearization.basis, linearization.world)

    def solve(self, basis, world, iterations, final_outline=True, rival=None):
        """Levenberg-Marquardt from (basis, world), the prior centred there. The outline is
        re-extracted every `refresh_every` steps (costs are compared on one point set). Returns
        the final linearization (with a fresh outline unless `final_outline` is off) and the
        total increment. rival: the data cost of the hypothesis this one competes with; still
        `prune_share` above it after `prune_after` steps, the solve stops there (a hypothesis
        that far behind has not been seen to catch up in the steps left, and the tests of
        other hypotheses were most of the tracker's time)."""
        settings = self.settings
        inverse_var, centre = self.prior(world)
        limits = LimitTest(self.model, basis)
        total = np.zeros(self.freedoms.size)
        current = self.linearize(basis, world)
        if not np.isfinite(current.cost):           # nothing of the model in the frame: no step to take
            return current, total
        if settings.hidden_leg_deg > 0:
            inverse_var, centre = self.hidden_leg_prior(world, current, inverse_var, centre)
        cost = current.cost + 0.5 * float((inverse_var * centre ** 2).sum())
        lam = settings.damping
        max_step = np.radians(settings.max_step_deg)
        rotations = len(self.freedoms.bones)
        frozen = np.zeros(self.freedoms.size, bool)     # bones held at a joint limit for this solve
        since = 0
        for step in range(iterations - 1):
            if (rival is not None and settings.prune_share > 0 and step == settings.prune_after
                    and current.cost > rival * (1 + settings.prune_share)):
                self.counts["pruned"] = self.counts.get("pruned", 0) + 1
                break
            if since >= settings.refresh_every:
                current = self.linearize(current.basis, current.world)
                cost = current.cost + 0.5 * float((inverse_var * (total - centre) ** 2).sum())
                since = 0
            H, g = current.normal_equations()
            H = H + np.diag(inverse_var)
            g = g + inverse_var * (total - centre)
            A = H + lam * np.diag(np.diag(H))
            # an active set: a bone whose step ran into its limit is held there, and the others
            # are solved without it
            A[frozen], A[:, frozen], g = 0.0, 0.0, np.where(frozen, 0.0, g)
            A[frozen, frozen] = 1.0
            delta = -np.linalg.solve(A, g)
            largest = np.abs(delta[:rotations]).max(initial=0.0)
            if largest > max_step:
                delta *= max_step / largest
            wanted = delta != 0
            trial_basis, trial_world, delta = self.step_with_limits(current.basis, current.world, delta, limits)
            frozen |= wanted & (delta == 0)
            trial = self.linearize(trial_basis, trial_world, current)
            since += 1
            trial_cost = trial.cost + 0.5 * float((inverse_var * (total + delta - centre) ** 2).sum())
            if trial_cost < cost:
                gain = (cost - trial_cost) / max(cost, 1e-12)
                current, cost, total = trial, trial_cost, total + delta
                lam = max(lam * 0.3, 1e-6)
                self.counts["accepted"] += 1
                if gain < settings.tolerance:
                    break
            else:
                lam *= 10.0
        if final_outline and current.model_mask is None:
            current = self.linearize(current.basis, current.world)
        return current, total


def registration_shift(fit, model_mask, box):
    """(dx, dy) working pixels moving the model's silhouette onto the subject's best, searched
    within `register_px`, or None when no shift gains `register_gain` IoU.

    A fast subject (a dog running at the camera's side, hand-held footage panned after it)
    moves farther between frames than the local fit reaches; for a fixed silhouette, overlap
    decides IoU, and the overlap of every shift is one correlation of the two masks."""
    radius = int(round(fit.settings.register_px))
    x0, y0, x1, y1 = box
    if radius <= 0 or model_mask is None or not model_mask.any():
        return None
    subject = fit.field.mask.astype(np.float32)
    padded = cv2.copyMakeBorder(subject, radius, radius, radius, radius, cv2.BORDER_CONSTANT, value=0)
    # the search window in padded coordinates: the model's box moved by up to `radius`
    window = padded[y0:y1 + 2 * radius, x0:x1 + 2 * radius]
    template = model_mask.astype(np.float32)
    if window.shape[0] < template.shape[0] or window.shape[1] < template.shape[1]:
        return None
    overlap = cv2.matchTemplate(window, template, cv2.TM_CCORR)
    area_model, area_subject = float(template.sum()), float(fit.field.area)
    iou = overlap / np.maximum(area_model + area_subject - overlap, 1.0)
    best = np.unravel_index(int(np.argmax(iou)), iou.shape)
    still = iou[radius, radius] if iou.shape[0] > radius and iou.shape[1] > radius else 0.0
    if iou[best] - still < fit.settings.register_gain:
        return None
    return float(best[1] - radius), float(best[0] - radius)


def _pin_arrays(pins, scale):
    """(bones, tail flags, targets in working pixels) from Pin-like records (.bone, .end 'head'
    or 'tail', .x, .y image pixels), or None without pins."""
    pins = list(pins or ())
    if not pins:
        return None
    bones = np.array([int(p.bone) for p in pins], np.int64)
    tails = np.array([p.end == "tail" for p in pins], np.float64)
    targets = np.array([(p.x, p.y) for p in pins], np.float64) * scale
    return bones, tails, targets


def root_rotation(model, world):
    """(3, 3) the root's world rotation without its scale."""
    frame = world[model.root_frames[0], :3, :3]
    return frame / np.sqrt(np.add.reduce(frame * frame, axis=0))    # np.linalg.norm(axis=0)'s arithmetic


def _confidence(iou, residual, ambiguity, settings):
    """1 for a tight fit; falls with IoU below 0.9, a mean residual above the Huber scale and a
    swap test whose two hypotheses fitted almost equally well (ambiguity 1)."""
    overlap = float(np.clip((iou - 0.5) / 0.4, 0.0, 1.0))
    tightness = float(np.clip(2.0 * settings.robust_px / max(residual, 1e-9), 0.0, 1.0))
    return overlap * tightness * (1.0 - 0.5 * ambiguity)


def _own(settings):
    """Settings made for another tracker (a TrackRun's default) give this tracker's defaults."""
    return settings if isinstance(settings, SilhouetteTrackerSettings) else SilhouetteTrackerSettings()


def start_tracking(model, basis, mask, P, subject_frame, settings=SilhouetteTrackerSettings(), boxes=None):
    """The reference pose at rest: nothing to predict yet. `mask`, `P` and `boxes` are checked
    and kept for the same signature as the paper's tracker (which measures a baseline there)."""
    settings = _own(settings)
    fit = _FrameFit(model, mask, P, subject_frame, settings)
    basis = np.array(basis, np.float64)
    return SilhouetteState(basis, np.zeros(fit.freedoms.size), root_rotation(model, fit.world_of(basis)))


def track_frame(model, previous, mask, P, subject_frame, settings=SilhouetteTrackerSettings(), boxes=None,
                pins=None, helper=None):
    """One frame: predict from the last frame's motion, fit, test leg swaps, score.

    model: TrackerModel; previous: the state of frame f-1 (a SilhouetteState; the paper tracker's
    state is accepted too and predicts no motion); mask: (H, W) bool; P: 3x4 or FrameCamera;
    subject_frame: 4x4 or SubjectFrame; boxes: unused (the fit needs no artist selections);
    pins: core.fit.Pin records, bone ends the artist placed at pixels on this frame (soft);
    helper: a core.second_process.SecondProcess holding `model`, or None. With one, the beam's
    branch track runs there while this frame is fitted here, and the other labellings after it
    (the result's `alternatives` is then a second_process.Pending: the next frame does not
    wait for them).
    """
    settings = _own(settings)
    field_ = subject_field(mask, settings.scale, settings.outline_step)
    beam = getattr(previous, "beam", None) if settings.beam_frames > 0 else None
    branch = None
    if beam is not None and helper is not None:
        branch = helper.submit(_track_one, model, beam[0], mask, P, subject_frame, _branch_settings(settings), pins,
                               None, urgent=True)
    result = _track_one(model, previous, mask, P, subject_frame, settings, pins, field_)
    if settings.beam_frames > 0:
        result = _beam_step(model, previous, result, mask, P, subject_frame, settings, pins, field_, branch)
    if settings.relabel_iterations > 0:
        side_on = result.side_on if settings.turn_with_body else None
        arguments = model, result.basis, result.cost, mask, P, subject_frame, settings, side_on, pins
        result.alternatives = (other_labellings(*arguments, field_) if helper is None
                               else helper.submit(other_labellings, *arguments, None))
    return result


def uses_second_process(settings):
    """Whether `track_frame` has work for a second process under these settings (the beam's
    branch tracks, the other labellings)."""
    settings = _own(settings)
    return settings.beam_frames > 0 or settings.relabel_iterations > 0


class OtherLabelling(NamedTuple):
    """A leg pair's other labelling at a tracked frame, built two ways, each (basis, its data
    cost over the tracked pose's, minus 1): `in_image`, each leg turned onto where its partner
    is seen (`exchanged_in_image`), and `by_angles`, the pair's joint angles exchanged
    (`swapped_increment`). The run's relabelling takes one of the two per pair
    (core.leg_labels.relabelled)."""

    in_image: tuple
    by_angles: tuple


def other_labellings(model, basis, cost, mask, P, subject_frame, settings, side_on=None, pins=None, field_=None):
    """Each leg pair's other labelling at a tracked pose `basis` (of data `cost`, on its own
    outline), for the run's relabelling (core.leg_labels), each built both ways of
    `OtherLabelling` and refitted for `relabel_iterations` steps; None where the exchange
    changes nothing or a leg of the pair is pinned (the artist's pins decide its labels there,
    and the run's relabelling keeps them: otherwise the motion term, seeing the correction's
    jump, undid it)."""
    if not np.isfinite(cost):       # a pose out of the frame: nothing to exchange it against
        return (None,) * len(LEG_PAIRS)
    fit = _FrameFit(model, mask, P, subject_frame, settings, pins, side_on, field_)
    world = forward_kinematics(model.skeleton, basis, root=model.armature_matrix)
    options = []
    for pair in LEG_PAIRS:
        deltas = (exchanged_in_image(fit, world, pair),
                  swapped_increment(model, world, fit.freedoms, fit.axes_at(world), pair))
        if not all(delta.any() for delta in deltas) or pinned_pair(fit, pair):
            options.append(None)
            continue
        built = []
        for delta in deltas:
            other, _ = fit.refit(basis, world, delta, settings.relabel_iterations)
            built.append((other.basis.copy(), other.cost / max(cost, 1e-12) - 1.0))
        options.append(OtherLabelling(*built))
    return tuple(options)


def _branch_settings(settings):
    """The beam's branch track: no swap tests and no branch of its own."""
    return replace(settings, beam_frames=0, swap_test=False)


def _beam_step(model, previous, result, mask, P, subject_frame, settings, pins, field_, branch=None):
    """A two-hypothesis beam over leg labellings. Where legs cross, one frame's silhouette barely
    tells the labellings apart, and the swap test commits to one; over the next frames, each
    labelling tracked with its own motion, the wrong one fits worse. So the runner-up of a close
    swap test is tracked alongside (without swap tests of its own) for up to `beam_frames`
    frames, and takes over when its data cost summed since the branch is `swap_margin` lower
    than this track's. Frames already returned keep their poses. branch: the branch's frame
    tracked in the second process (a Pending), or None to track it here."""
    beam = getattr(previous, "beam", None)
    if beam is not None:
        other_state, other_sum, own_sum, age = beam
        other = (_track_one(model, other_state, mask, P, subject_frame, _branch_settings(settings), pins, field_)
                 if branch is None else branch.value())
        other_sum, own_sum, age = other_sum + other.cost, own_sum + result.cost, age + 1
        result.counts["beam_frames"] = 1
        if other_sum < own_sum * (1 - settings.swap_margin):
            other.counts.update(result.counts, beam_switched=1)
            other.switched = True
            return other
        result.beam = (other.state, other_sum, own_sum, age) if age < settings.beam_frames else None
    elif result.runner_up is not None:
        state, cost = result.runner_up
        result.beam = (state, cost, result.cost, 0)
    return result


def _track_one(model, previous, mask, P, subject_frame, settings, pins, field_):
    """One frame of one track (each of the beam's tracks takes one); field_: the mask's
    SubjectField, made once for both."""
    basis = np.array(previous.basis, np.float64)
    world = forward_kinematics(model.skeleton, basis, root=model.armature_matrix)
    side_on = getattr(previous, "side_on", None)
    if side_on is None:         # a state from elsewhere (the paper's tracker): side-on as it stands
        side_on = root_rotation(model, world)
    fit = _FrameFit(model, mask, P, subject_frame, settings, pins, side_on if settings.turn_with_body else None, field_)
    velocity = getattr(previous, "velocity", None)
    if velocity is None or len(velocity) != fit.freedoms.size:
        velocity = np.zeros(fit.freedoms.size)
    prediction = settings.velocity_share * velocity
    start_basis, start_world, prediction = fit.step_with_limits(basis, world, prediction, LimitTest(model, basis))
    if settings.register_px > 0 and fit.freedoms.translate:
        shift = registration_shift(fit, *fit.model_mask(start_world))
        if shift is not None:
            fit.counts["registered"] = 1
            jump = fit.shift_increment(start_world, shift)
            start_basis, start_world = apply_increment(model, start_basis, start_world, fit.freedoms, jump, fit.axes_at(start_world))
            prediction = prediction + jump
    best, total = fit.solve(start_basis, start_world, settings.iterations)
    pinned = frozenset((int(p.bone), p.end) for p in pins or ())
    if not np.isfinite(best.cost):
        # the model is out of the frame (it followed the subject out, or the camera jumped): no
        # hypothesis can be scored there, so the predicted pose is kept, its motion dropped and
        # the frame flagged
        errors, valid = best.component_errors()
        return SilhouetteResult(best.basis.copy(), errors, 0.0, valid, dict(fit.counts), 0.0, True, (),
                                np.zeros(fit.freedoms.size), side_on, best.cost, pinned=pinned)
    motion = prediction + total
    swapped, ambiguity, runner_up = [], 0.0, None
    if settings.swap_test:
        best, motion, swapped, ambiguity, runner_up = swap_tests(fit, best, motion)
    if fit.freedoms.yaw and fit.freedoms.translate and best.iou(fit) < settings.turn_test_iou:
        best, motion = turned_round(fit, best, motion)
    if settings.reach_share > 0:
        best, motion = reach_uncovered(fit, best, motion)
    # a joint pinned here and not on the last frame: the artist's correction of a pose that was
    # wrong by an unknown amount, so how far the pins moved it is not motion to predict again
    # (carried on, it overshoots the next frames: docs/tracker_beyond.md, "Corrections")
    correction = bool(pinned - getattr(previous, "pinned", frozenset()))
    if correction:
        motion = np.zeros_like(motion)
    errors, valid = best.component_errors()
    iou = best.iou(fit)
    confidence = _confidence(iou, best.mean_residual(), ambiguity, settings)
    counts = dict(fit.counts)
    if runner_up is not None:       # its gap taken over this track's final cost
        velocity = np.zeros_like(runner_up[2]) if correction else runner_up[2]
        runner_up = (SilhouetteState(runner_up[1], velocity, side_on, pinned=pinned), best.cost + runner_up[0])
    return SilhouetteResult(best.basis.copy(), errors, iou, valid, counts, confidence,
                            confidence < settings.min_confidence, tuple(swapped), motion, side_on,
                            best.cost, None, runner_up, pinned=pinned)
