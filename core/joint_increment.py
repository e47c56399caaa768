"""A whole-body pose increment: every free bone turned about a world axis through its head at once,
plus a rigid motion of the whole model, and the exact image-space derivative of skinned points
with respect to each of those freedoms.

The silhouette tracker's parameters are such increments from the current pose. A rotation of
bone k by dθ about the world unit axis u through its head h_k moves every point p skinned to a
bone of k's subtree by dθ * u x (p - h_k); a skinned point is a weighted sum of its bones'
transforms, so its derivative is the weighted sum over the bones in k's subtree. Applying an
increment composes it onto the Blender basis (basis @ local rotation), so unmoved bones stay
bit-identical, as in PoseState; followers (IK paw bones) move rigidly with their tracker parent.
"""

from dataclasses import dataclass

import numpy as np

from .pose_state import axis_angle_matrix
from .rotations import matrix_to_euler
from .skeleton import forward_kinematics


@dataclass(frozen=True)
class Freedoms:
    """The increment's layout: rotations (bone, axis column of the subject frame), then root
    translation along subject x and y, then optional translation along subject z (towards or
    away from a camera facing the plane: the subject grows or shrinks in the image), then the
    optional whole-body turns about the root's head: tilt about subject z (in the plane: a dog
    sitting up, rearing) and yaw about subject y."""

    bones: np.ndarray        # (R,) bone per rotation
    axes: np.ndarray         # (R,) 0, 1, 2: subject x, y or z
    translate: bool = True
    yaw: bool = False
    depth: bool = False
    tilt: bool = False

    @property
    def size(self):
        return len(self.bones) + 2 * self.translate + self.depth + self.tilt + self.yaw


def local_axis_rotations(world, bones, axes_world, angles):
    """(R, 4, 4) local rotations: turning bone b's frame by `angle` about world axis a."""
    frames = world[bones, :3, :3]
    frames = frames / np.linalg.norm(frames, axis=1, keepdims=True)
    local_axes = np.einsum("rji,rj->ri", frames, axes_world)
    x, y, z = (local_axes / np.linalg.norm(local_axes, axis=1, keepdims=True)).T
    zero = np.zeros_like(x)
    k = np.stack([np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1), np.stack([-y, x, zero], -1)], -2)
    angles = np.asarray(angles, np.float64)[:, None, None]
    out = np.tile(np.eye(4), (len(bones), 1, 1))
    out[:, :3, :3] = np.eye(3) + np.sin(angles) * k + (1 - np.cos(angles)) * (k @ k)
    return out


def rotated_basis(basis, world, freedoms, delta, subject_axes):
    """A copy of `basis` with the increment's bone rotations composed on (no kinematics: a
    joint-limit test needs only the bones' own bases)."""
    basis = basis.copy()
    rotations = delta[:len(freedoms.bones)]
    moved = rotations != 0
    if moved.any():
        bones = freedoms.bones[moved]
        local = local_axis_rotations(world, bones, subject_axes[:, freedoms.axes[moved]].T, rotations[moved])
        for bone, rotation in zip(bones, local):
            basis[bone] = basis[bone] @ rotation
    return basis


def apply_increment(model, basis, world, freedoms, delta, subject_axes):
    """The pose (basis, world) after `delta` (freedoms.size,) from (basis, world)."""
    old_basis, basis = basis, rotated_basis(basis, world, freedoms, delta, subject_axes)
    count = len(freedoms.bones)
    rigid = np.eye(4)
    index = count
    if freedoms.translate:
        rigid[:3, 3] = subject_axes[:, 0] * delta[index] + subject_axes[:, 1] * delta[index + 1]
        index += 2
    if freedoms.depth:
        rigid[:3, 3] += subject_axes[:, 2] * delta[index]
        index += 1
    head = world[model.root_frames[0], :3, 3]
    for used, axis in ((freedoms.tilt, 2), (freedoms.yaw, 1)):
        if used:
            if delta[index]:
                turn = np.eye(4)
                turn[:3, :3] = axis_angle_matrix(subject_axes[:, axis], delta[index])
                turn[:3, 3] = head - turn[:3, :3] @ head
                rigid = rigid @ turn
            index += 1
    return _with_followers(model, old_basis, basis, world, rigid)


def _with_followers(model, old_basis, basis, old_world, rigid):
    """Forward kinematics of the new basis with the world motion `rigid` applied above every
    Blender root; followers are carried by their tracker parent's motion (keeping any rotation
    of their own in `basis`)."""
    roots = model.root_frames
    slot = {int(r): k for k, r in enumerate(roots)}
    follower = np.zeros(len(basis), bool)
    follower[model.followers] = True
    if not np.array_equal(rigid, np.eye(4)):
        for k, root in enumerate(roots):
            if not follower[root]:
                inverse = model.inverse_root_rest[k]
                basis[root] = inverse @ rigid @ np.linalg.inv(inverse) @ basis[root]
    world = forward_kinematics(model.skeleton, basis, root=model.armature_matrix)
    if len(model.followers):
        for f in model.followers:
            parent = model.parents[f]
            motion = world[parent] @ np.linalg.inv(old_world[parent])
            own = np.linalg.inv(old_basis[f]) @ basis[f]
            basis[f] = model.inverse_root_rest[slot[int(f)]] @ motion @ old_world[f] @ own
        world = forward_kinematics(model.skeleton, basis, root=model.armature_matrix)
    return basis, world


def point_jacobian(model, world, freedoms, subject_axes, points, joints, coefficients, P):
    """(n, 2, N) derivative of the pixels of skinned points.

    points: (n, M, 3) each point's per-influence skinned position times its coefficient (the
    skin weight times the edge interpolation), joints (n, M) the influence bones, coefficients
    (n, M); their sums over M are the points' world positions. P: (3, 4) projection.
    """
    position = points.sum(axis=1)                                      # (n, 3)
    columns = []
    if len(freedoms.bones):
        # per point, the coefficient mass and first moment of each bone's influences, then
        # summed over each freedom's subtree by one matrix product
        n, m = joints.shape
        count = len(model.parents)
        flat = (np.arange(n)[:, None] * count + joints).ravel()
        mass_j = np.bincount(flat, coefficients.ravel(), minlength=n * count).reshape(n, count)
        first_j = np.stack([np.bincount(flat, points[..., i].ravel(), minlength=n * count) for i in range(3)],
                           axis=1).reshape(n, count, 3)
        subtree = model.subtree[freedoms.bones].T.astype(np.float64)  # (J, R)
        mass = mass_j @ subtree                                           # (n, R)
        first = np.transpose(np.transpose(first_j, (0, 2, 1)) @ subtree, (0, 2, 1))   # (n, R, 3)
        heads = world[freedoms.bones, :3, 3]                              # (R, 3)
        arm = first - mass[:, :, None] * heads[None]
        axes = subject_axes[:, freedoms.axes].T                           # (R, 3)
        columns.append(np.cross(np.broadcast_to(axes, arm.shape), arm))
    n = len(position)
    if freedoms.translate:
        columns.append(np.broadcast_to(subject_axes[:, :2].T, (n, 2, 3)))
    if freedoms.depth:
        columns.append(np.broadcast_to(subject_axes[:, 2], (n, 1, 3)))
    head = world[model.root_frames[0], :3, 3]
    for used, axis in ((freedoms.tilt, 2), (freedoms.yaw, 1)):
        if used:
            columns.append(np.cross(subject_axes[:, axis], position - head)[:, None])
    velocity = np.concatenate(columns, axis=1)                          # (n, N, 3)
    homogeneous = position @ P[:, :3].T + P[:, 3]
    w = homogeneous[:, 2]
    rate = velocity @ P[:, :3].T                                        # (n, N, 3)
    jac = (rate[:, :, :2] * w[:, None, None] - homogeneous[:, None, :2] * rate[:, :, 2:]) / (w ** 2)[:, None, None]
    return np.transpose(jac, (0, 2, 1))


class LimitTest:
    """Which bone rotations break their joint limits or a locked axis, against a start pose (a
    limit already broken at the start may only be approached, as in PoseState).

    The start's Euler angles are taken once: the fit tests every free bone several times a
    step, and the start is fixed for a whole solve. Vectorized per Euler order."""

    def __init__(self, model, start_basis):
        skeleton = model.skeleton
        self.free = skeleton.free_axes
        self.low, self.high = skeleton.limits[:, :, 0], skeleton.limits[:, :, 1]
        self.checked = ~self.free.all(axis=1) | np.isfinite(self.low).any(axis=1) | np.isfinite(self.high).any(axis=1)
        self.orders = np.asarray(skeleton.euler_orders, dtype=object)
        self.start = np.zeros((len(self.free), 3))
        for order in set(self.orders[self.checked]):
            rows = np.flatnonzero(self.checked & (self.orders == order))
            self.start[rows] = matrix_to_euler(_unit(start_basis[rows, :3, :3]), order)

    def violations(self, basis, bones):
        """(len(bones),) True where bone's rotation in `basis` breaks a limit."""
        bones = np.asarray(bones, np.int64)
        bad = np.zeros(len(bones), bool)
        checked = self.checked[bones]
        orders = self.orders[bones]
        for order in set(orders[checked]):
            rows = np.flatnonzero(checked & (orders == order))
            chosen = bones[rows]
            before = self.start[chosen]
            after = matrix_to_euler(_unit(basis[chosen, :3, :3]), order)
            locked_moved = np.any((np.abs(after - before) > 1e-9) & ~self.free[chosen], axis=1)
            low, high = self.low[chosen], self.high[chosen]
            excess_before = np.maximum(low - before, 0) + np.maximum(before - high, 0)
            excess_after = np.maximum(low - after, 0) + np.maximum(after - high, 0)
            bad[rows] = locked_moved | np.any(excess_after > excess_before + 1e-12, axis=1)
        return bad


def _unit(rotation):
    """Rotation part of (..., 3, 3) matrices whose columns may carry a bone scale."""
    return rotation / np.linalg.norm(rotation, axis=-2, keepdims=True)
