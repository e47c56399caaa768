"""Step 3, the initial fit: place, scale and pose the reference model on one frame so that its
projected silhouette lies slightly inside the subject's mask, optionally pulled by joint pins.

The paper has the artist do this by hand; here a coarse placement (facing, scale and in-plane
position from the mask's area and centroid) is followed by a pattern search over the freedoms the
paper allows the artist: root translation in the subject plane, rotation about the plane normal
and global scale; bone rotations about the plane normal (locked bones never, joint limits hold);
per-bone scales, symmetric pairs together. Every move is a rigid or scaling motion applied through
the tracker's PoseState, so bones that ride along with a leg (IK paw bones) follow it, and the
result is an ordinary, editable Blender pose.
"""

from dataclasses import dataclass, field

import cv2
import numpy as np

from .errors import InputError
from .pose_state import PoseState, axis_angle_matrix
from .silhouette import bounding_box, covering_triangles, project, rasterize
from .skeleton import forward_kinematics
from .skinning import linear_blend_skinning


@dataclass
class FitSettings:
    inside_margin: float = 2.0          # px the target mask is eroded by: "slightly inside"
    outside_cost: float = 1.0           # a model pixel outside the target costs this many uncovered target pixels
    pin_sigma: float = 0.04             # pin error scale, as a fraction of sqrt(mask area)
    pin_weight: float = 1.0             # weight of the pin term against the silhouette term
    rounds: int = 10                    # pattern-search rounds over all moves
    angle_step: float = np.radians(16)  # first step of every rotation
    translation_step: float = 0.06      # first step of root translation, fraction of model height
    scale_step: float = 0.08            # first step of a log-scale (global and per bone)
    min_step_fraction: float = 1 / 16   # a move is dropped once its step has shrunk this much
    far_step: float = 2.5               # a move also tries this many steps at once
    fit_bone_scales: bool = True
    max_bone_scale: float = 1.35        # per-bone scales stay within [1/max, max] of the start
    rotate_bones: bool = True
    try_both_facings: bool = True       # test the model facing both ways along the plane's x axis
    working_height: int = 240           # px: the image is evaluated at this height (if smaller) for speed
    refine_iterations: int = 24         # Levenberg-Marquardt steps of each refinement (0: none)

    @property
    def progress_steps(self):
        """Pattern-search rounds at most (the progress bar's length)."""
        return self.rounds * (3 if self.fit_bone_scales else 2)


@dataclass
class Pin:
    """The artist's 2D position for one joint: a bone's head or tail at pixel (x, y)."""
    bone: int
    end: str        # 'head' or 'tail'
    x: float
    y: float


@dataclass
class FitResult:
    basis: np.ndarray            # (J, 4, 4) the fitted pose
    iou: float                   # silhouette IoU against the (uneroded) mask
    outside_fraction: float      # share of the model's silhouette outside the mask
    pin_errors: np.ndarray       # (P,) pixel error per pin
    evaluations: int
    history: list = field(default_factory=list)


def silhouette_triangles(model, world, P):
    """(T, 3, 2) the skinned mesh's projected triangles whose union is its silhouette."""
    vertices = linear_blend_skinning(model.rest_vertices, model.skin, world @ model.inverse_rest,
                                     model.skeleton.deform)
    pixels, _ = project(P, vertices)
    return covering_triangles(pixels.take(model.triangles, axis=0), model.closed)


def silhouette_of(model, world, P, shape, box=None):
    """The model's rasterized silhouette for world bone matrices (bool, `box` crop or whole image)."""
    return rasterize(silhouette_triangles(model, world, P), shape, box)


def joints_of(model, world, P):
    """Projected heads and tails (J, 2) each."""
    heads = world[:, :3, 3]
    tails = heads + world[:, :3, 1] * model.skeleton.lengths[:, None]
    return project(P, heads)[0], project(P, tails)[0]


def _about(point, linear):
    transform = np.eye(4)
    transform[:3, :3] = linear
    transform[:3, 3] = point - linear @ point
    return transform


def _move_all(state, transform):
    """Apply a world transform to the whole model (every Blender root, followers included)."""
    model = state.model
    state.world = transform @ state.world
    roots = model.root_frames
    state.basis[roots] = model.inverse_root_rest @ state.world[roots]


def _scale_bones(state, bones, factor):
    """Scale bones (and their subtrees, as Blender inherits scale); followers ride with their leader."""
    model = state.model
    old_world = state.world.copy()
    state.basis[bones, :3, :3] *= factor
    world = forward_kinematics(model.skeleton, state.basis, root=model.armature_matrix)
    for follower in sorted(model.followers, key=lambda f: model.depth[f]):
        leader = model.parents[follower]
        world[follower] = world[leader] @ np.linalg.inv(old_world[leader]) @ old_world[follower]
        slot = list(model.root_frames).index(follower)
        state.basis[follower] = model.inverse_root_rest[slot] @ world[follower]
    state.world = world


def _whole(transform_of):
    """A move of the whole model by transform_of(state, step); always possible (a move that
    cannot be made returns None)."""
    def move(state, step):
        _move_all(state, transform_of(state, step))
        return True
    return move


class _Search:
    """Pattern search over moves; each move changes the state in place and can be undone."""

    def __init__(self, state, cost, settings, plane_axes, height):
        self.state, self.cost, self.settings = state, cost, settings
        model = state.model
        skeleton = model.skeleton
        normal = plane_axes[:, 2]
        self.moves = [
            (_whole(lambda s, step, axis=plane_axes[:, 0]: _shift(axis * step)), settings.translation_step * height),
            (_whole(lambda s, step, axis=plane_axes[:, 1]: _shift(axis * step)), settings.translation_step * height),
            (_whole(lambda s, step: _about(_centre(s), axis_angle_matrix(normal, step))), settings.angle_step),
            (_whole(lambda s, step: _about(_centre(s), np.eye(3) * np.exp(step))), settings.scale_step),
        ]
        in_component = model.components >= 0
        self.global_moves = list(range(len(self.moves)))
        if settings.rotate_bones:
            for bone in np.argsort(model.depth, kind="stable"):
                if in_component[bone] and not skeleton.locked[bone] and model.parents[bone] >= 0 \
                        and bone not in model.followers:
                    self.moves.append((lambda s, step, b=int(bone): s.rotate(b, normal, step), settings.angle_step))
        self.rotation_moves = list(range(len(self.global_moves), len(self.moves)))
        self.scale_log = {}
        if settings.fit_bone_scales:
            seen = set()
            for bone in np.flatnonzero(in_component):
                partner = int(skeleton.mirror[bone])
                pair = tuple(sorted({int(bone), partner} - {-1}))
                if pair not in seen and skeleton.lengths[bone] > 0 and bone not in model.followers \
                        and model.parents[bone] >= 0:
                    seen.add(pair)
                    self.scale_log[pair] = 0.0
                    self.moves.append((lambda s, step, p=pair: self._scale_pair(s, p, step), settings.scale_step))
        self.limit = np.log(settings.max_bone_scale)
        self.scale_moves = list(range(len(self.global_moves) + len(self.rotation_moves), len(self.moves)))

    def _scale_pair(self, state, pair, step):
        new = self.scale_log[pair] + step
        if abs(new) > self.limit:
            return None
        self.scale_log[pair] = new
        _scale_bones(state, list(pair), np.exp(step))
        return True

    def run(self, stages, history, progress=None):
        """Pattern search over each stage's moves in turn, each with fresh steps; a step grows
        after a success and halves after a failure. stages: lists of move-group names."""
        for names in stages:
            moves = [k for name in names for k in getattr(self, f"{name}_moves")]
            self._search(moves, self.settings.rounds, history, progress, len(history) - 1)
        return history

    def _search(self, moves, rounds, history, progress, done):
        state, settings = self.state, self.settings
        first = np.array([self.moves[k][1] for k in moves])
        steps = first.copy()
        best = history[-1]
        total = settings.progress_steps
        for round_index in range(rounds):
            for slot, k in enumerate(moves):
                if steps[slot] < first[slot] * settings.min_step_fraction:
                    continue
                move = self.moves[k][0]
                improved = False
                # a far step too: a leg often has to swing past a worse pose to reach the mask's leg
                for factor in (1.0, -1.0, settings.far_step, -settings.far_step):
                    snapshot = (state.basis.copy(), state.world.copy(), dict(self.scale_log))
                    if move(state, factor * steps[slot]) is None:
                        state.basis, state.world, self.scale_log = snapshot
                        continue
                    cost = self.cost(state)
                    if cost < best - 1e-9:
                        best, improved = cost, True
                        break
                    state.basis, state.world, self.scale_log = snapshot
                steps[slot] = min(steps[slot] * 1.5, 2 * first[slot]) if improved else steps[slot] * 0.5
            history.append(best)
            if progress is not None:
                progress(min(done + round_index + 1, total), total)
            if (steps < first * settings.min_step_fraction).all():
                break


def _shift(offset):
    transform = np.eye(4)
    transform[:3, 3] = offset
    return transform


def _centre(state):
    return state.world[:, :3, 3].mean(axis=0)


def fit_initial_pose(model, mask, P, subject_frame, *, start_basis=None, pins=(), settings=None, progress=None):
    """Fit a TrackerModel to `mask` (H, W bool) seen through P (3x4, world to pixels).

    subject_frame: 4x4 world-from-subject (x travel, y up, z plane normal). Pins are Pin records.
    Returns a FitResult whose basis is the fitted pose.
    """
    settings = settings or FitSettings()
    mask = np.asarray(mask, bool)
    if mask.ndim != 2 or not mask.any():
        raise InputError("the subject mask on the fit frame is empty: segment the subject first")
    if mask.all():
        raise InputError("the subject mask on the fit frame covers the whole image")
    skeleton = model.skeleton
    basis = np.tile(np.eye(4), (len(skeleton), 1, 1)) if start_basis is None else np.asarray(start_basis, np.float64)
    state = PoseState(model, basis)
    plane_axes = np.asarray(subject_frame, np.float64)[:3, :3]
    plane_axes = plane_axes / np.linalg.norm(plane_axes, axis=0)

    # evaluate on a reduced image: the mask shrunk, P scaled to match
    scale = min(1.0, settings.working_height / mask.shape[0])
    shape = (max(1, round(mask.shape[0] * scale)), max(1, round(mask.shape[1] * scale)))
    small = cv2.resize(mask.astype(np.float32), shape[::-1], interpolation=cv2.INTER_AREA) > 0.5 if scale < 1 else mask
    P_small = np.diag([scale, scale, 1.0]) @ np.asarray(P, np.float64)
    margin = max(settings.inside_margin * scale, 0.0)
    target = cv2.erode(small.astype(np.uint8), cv2.getStructuringElement(
        cv2.MORPH_ELLIPSE, (int(2 * np.ceil(margin) + 1),) * 2)).astype(bool) if margin > 0 else small
    if not target.any():
        target = small
    target_area = int(target.sum())
    area_small = int(small.sum())
    points = np.argwhere(small)[:, ::-1].astype(float)
    box = bounding_box(points, shape, margin=int(0.6 * np.sqrt(area_small)) + 4)
    region = target[box[1]:box[3], box[0]:box[2]]
    pins = list(pins)
    pin_scale = settings.pin_sigma * np.sqrt(area_small)
    counter = {"evaluations": 0}

    def pin_errors(world):
        heads, tails = joints_of(model, world, P_small)
        return np.array([np.hypot(*((heads if p.end == "head" else tails)[p.bone] - (p.x * scale, p.y * scale)))
                         for p in pins])

    def cost(candidate):
        counter["evaluations"] += 1
        silhouette = silhouette_of(model, candidate.world, P_small, shape, box)
        outside = np.count_nonzero(silhouette & ~region)
        uncovered = np.count_nonzero(region & ~silhouette)
        value = (settings.outside_cost * outside + uncovered) / target_area
        if pins:
            value += settings.pin_weight * float(np.mean(np.square(pin_errors(candidate.world) / pin_scale)))
        return value

    # the model stands in the Subject Plane, nose along its x, back up along its y
    _move_all(state, _onto_plane(model, state.world, np.asarray(subject_frame, np.float64)))

    # coarse placement for each facing: area -> scale, centroid -> in-plane position
    mask_centroid = points.mean(axis=0) + 0.5
    whole = (0, 0, shape[1], shape[0])
    candidates = []
    for facing in ([0.0, np.pi] if settings.try_both_facings else [0.0]):
        trial = PoseState(model, state.basis)
        if facing:
            _move_all(trial, _about(_centre(trial), axis_angle_matrix(plane_axes[:, 1], facing)))
        for _ in range(3):
            silhouette = silhouette_of(model, trial.world, P_small, shape, whole)
            area = silhouette.sum()
            if area == 0:
                raise InputError("the reference model does not project into the image: check the camera and the Subject Plane")
            centroid = np.argwhere(silhouette)[:, ::-1].mean(axis=0) + 0.5
            centre = _centre(trial)
            _move_all(trial, _about(centre, np.eye(3) * np.sqrt(area_small / area)))
            _move_all(trial, _shift(_plane_shift(P_small, _centre(trial), plane_axes, centroid, mask_centroid)))
        candidates.append((cost(trial), trial))
    _, state = min(candidates, key=lambda item: item[0])

    height = float(np.ptp(state.world[:, :3, 3] @ plane_axes[:, 1]) + 1e-9)
    search = _Search(state, cost, settings, plane_axes, height)
    history = [cost(state)]

    def refine():
        """The contour fit from the search's pose, kept when the fit's own cost falls."""
        if settings.refine_iterations > 0:
            candidate = PoseState(model, _refine(model, search.state.basis, mask, P, subject_frame, pins,
                                                 settings.refine_iterations))
            value = cost(candidate)
            if value < history[-1]:
                search.state = candidate
                history.append(value)

    # placement, then the pose, refined; bone scales only once the pose is as good as it gets,
    # so a rig that matches the animal keeps its proportions
    search.run([["global"], ["global", "rotation"]], history, progress)
    refine()
    if settings.fit_bone_scales:
        search.run([["rotation", "scale"]], history, progress)
        refine()
    state = search.state

    silhouette = silhouette_of(model, state.world, P, mask.shape)
    union = np.count_nonzero(silhouette | mask)
    heads, tails = joints_of(model, state.world, P)
    errors = np.array([np.hypot(*((heads if p.end == "head" else tails)[p.bone] - (p.x, p.y))) for p in pins])
    return FitResult(
        basis=state.basis.copy(),
        iou=np.count_nonzero(silhouette & mask) / union if union else 0.0,
        outside_fraction=np.count_nonzero(silhouette & ~mask) / max(np.count_nonzero(silhouette), 1),
        pin_errors=errors, evaluations=counter["evaluations"], history=history,
    )


def _refine(model, basis, mask, P, subject_frame, pins, iterations):
    """The pattern search's pose refined by the silhouette tracker's fit: all joints at once
    against the outline distance (and the pins), joint limits and locked bones kept. The search
    steps one freedom at a time on pixel counts and stalls a few degrees short; the contour fit
    has gradients but needs a start this close. The body stays facing along the Subject Plane
    and in it (no yaw, no depth): the fit's global scale stands for the distance. A leg the
    silhouette does not show is left to the pins (no pull towards its partner: that is a
    tracking prior)."""
    from .silhouette_tracker import SilhouetteState, SilhouetteTrackerSettings, track_frame

    settings = SilhouetteTrackerSettings(iterations=iterations, refresh_every=3, prior_deg=90.0, prior_px=60.0,
                                         velocity_share=0.0, root_yaw=False, root_depth=False,
                                         register_px=0.0, hidden_leg_deg=0.0, relabel_iterations=0)
    start = SilhouetteState(np.asarray(basis, np.float64), None)
    return track_frame(model, start, mask, P, subject_frame, settings, pins=pins).basis


def _onto_plane(model, world, subject_frame):
    """The rigid world motion putting the model's centre at the subject frame's origin with its
    head-ward direction along the frame's x and its paws-to-back direction along its y.

    The directions come from the components: head bones against hind-leg roots, torso against
    leg tips. Without a head or legs the model keeps its orientation and is only moved.
    """
    from .components import HEAD, LEGS, TORSO

    heads = world[:, :3, 3]
    tails = heads + world[:, :3, 1] * model.skeleton.lengths[:, None]
    components = model.components
    centre = heads.mean(axis=0)
    legs = np.isin(components, LEGS)
    hind = np.isin(components, LEGS[2:])
    linear = np.eye(3)
    if (components == HEAD).any() and hind.any() and legs.any() and (components == TORSO).any():
        forward = heads[components == HEAD].mean(axis=0) - heads[hind].mean(axis=0)
        up = heads[components == TORSO].mean(axis=0) - tails[legs].mean(axis=0)
        x = forward / np.linalg.norm(forward)
        y = up - (up @ x) * x
        if np.linalg.norm(y) > 1e-9:
            y /= np.linalg.norm(y)
            model_axes = np.column_stack([x, y, np.cross(x, y)])
            plane_axes = subject_frame[:3, :3] / np.linalg.norm(subject_frame[:3, :3], axis=0)
            linear = plane_axes @ model_axes.T
    motion = _about(centre, linear)
    motion[:3, 3] += subject_frame[:3, 3] - centre
    return motion


def _plane_shift(P, centre, plane_axes, from_pixel, to_pixel):
    """The world move within the subject plane's directions that carries `centre`'s image from
    `from_pixel` to `to_pixel` (linear in the two in-plane offsets)."""
    P = np.asarray(P, np.float64)

    def offsets_for(pixel):
        u, v = pixel
        rows = np.array([P[0] - u * P[2], P[1] - v * P[2]])
        return np.linalg.lstsq(rows[:, :3] @ plane_axes[:, :2], -(rows[:, :3] @ centre + rows[:, 3]), rcond=None)[0]

    return plane_axes[:, :2] @ (offsets_for(to_pixel) - offsets_for(from_pixel))
