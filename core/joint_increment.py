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
from functools import cached_property

import numpy as np

from .pose_state import axis_angle_matrix
from .rotations import AXES, euler_to_matrix, matrix_to_euler
from .skeleton import forward_kinematics


@dataclass(frozen=True)
class Freedoms:
    """The increment's layout: rotations (bone, axis column of the body axes, see FreedomAxes),
    then root translation along subject x and y, then optional translation along subject z
    (towards or away from a camera facing the plane: the subject grows or shrinks in the image),
    then the optional whole-body turns about the root's head: tilt about the body's z (a dog
    sitting up, rearing) and yaw about subject y. `axes` arguments below are FreedomAxes, or one
    (3, 3) array of the subject axes serving as both."""

    bones: np.ndarray        # (R,) bone per rotation
    axes: np.ndarray         # (R,) 0, 1, 2: the body's x, y or z
    translate: bool = True
    yaw: bool = False
    depth: bool = False
    tilt: bool = False

    @property
    def size(self):
        return len(self.bones) + 2 * self.translate + self.depth + self.tilt + self.yaw

    @cached_property
    def distinct(self):
        """No bone has two rotations (leg abduction off): the steps' tests can go row by row."""
        return len(np.unique(self.bones)) == len(self.bones)


@dataclass(frozen=True)
class FreedomAxes:
    """The world directions of the freedoms, as (3, 3) columns x, y, z: `plane`, the Subject
    Plane's axes, which the root moves along and yaws about; `body`, the plane's axes turned
    about its up axis by the body's heading since it stood side-on in the plane, which the bones
    and the whole-body tilt turn about. Side-on the two agree; on an animal that has turned
    towards the camera a leg still swings in its own sagittal plane and the tilt still pitches
    the body, where turns about the plane's normal would roll it onto its side."""

    plane: np.ndarray
    body: np.ndarray

    @staticmethod
    def of(axes):
        """FreedomAxes from FreedomAxes, or from one (3, 3) array serving as both."""
        return axes if isinstance(axes, FreedomAxes) else FreedomAxes(axes, axes)

    @staticmethod
    def heading(plane, turn, handedness=None):
        """The plane's axes with the body's turned about the plane's up axis as far as the world
        rotation `turn` (3, 3) turns the plane's forward axis round it (its heading; its tilt
        and roll are left out, so the bones' axis stays level). handedness: the sign of the
        plane's determinant, when the caller keeps it."""
        x, y = plane[:, 0], plane[:, 1]
        forward = turn @ x
        level = forward - (forward @ y) * y
        length = np.sqrt(level @ level)     # np.linalg.norm's arithmetic
        if length < 1e-9:                   # pointing straight up or down: no heading
            return FreedomAxes(plane, plane)
        level = level / length
        if handedness is None:
            handedness = np.sign(np.linalg.det(plane))
        cross = np.array([level[1] * y[2] - level[2] * y[1], level[2] * y[0] - level[0] * y[2],
                          level[0] * y[1] - level[1] * y[0]])
        return FreedomAxes(plane, np.column_stack([level, y, handedness * cross]))


def axis_generators(world, bones, axes_world):
    """(k, k @ k), each (R, 3, 3): the cross-product matrix of each world axis seen in its bone's
    frame, and its square: all a turn about it needs but the angle (a step's halvings reuse
    them)."""
    frames = world[bones, :3, :3]
    # sums of three squares written out, in the reductions' order (short-row reductions are slow)
    frames = frames / np.sqrt(frames[:, 0:1] * frames[:, 0:1] + frames[:, 1:2] * frames[:, 1:2]
                              + frames[:, 2:3] * frames[:, 2:3])
    local_axes = np.einsum("rji,rj->ri", frames, axes_world)
    x, y, z = local_axes.T
    length = np.sqrt(x * x + y * y + z * z)
    x, y, z = x / length, y / length, z / length
    k = np.zeros((len(bones), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 0], k[:, 1, 2], k[:, 2, 0], k[:, 2, 1] = -z, y, z, -x, -y, x
    return k, k @ k


def local_axis_rotations(world, bones, axes_world, angles, generators=None):
    """(..., R, 4, 4) local rotations: turning bone b's frame by `angle` about world axis a, for
    angles (..., R) (the bones' local axes are taken once for every level of angles).
    generators: axis_generators(world, bones, axes_world), when the caller has them."""
    k, square = axis_generators(world, bones, axes_world) if generators is None else generators
    angles = np.asarray(angles, np.float64)[..., None, None]
    out = np.zeros(angles.shape[:-2] + (4, 4))
    out[..., 3, 3] = 1.0
    out[..., :3, :3] = np.eye(3) + np.sin(angles) * k + (1 - np.cos(angles)) * square
    return out


def turned_bases(basis, world, freedoms, rows, angles, axes, generators=None):
    """(..., len(rows), 4, 4): the bases of the bones of rotation `rows` turned by `angles`
    (..., len(rows)) about the rows' body axes, without kinematics (a joint-limit test needs
    only the bones' own bases). A bone with two rows (leg abduction) has both composed on, in
    row order, in the entries of each. generators: the rows' axis_generators, when the caller
    has them."""
    bones = freedoms.bones[rows]
    local = local_axis_rotations(world, bones, row_axes(freedoms, rows, axes), angles, generators)
    if freedoms.distinct or len(np.unique(bones)) == len(bones):
        return basis.take(bones, axis=0) @ local
    turned = np.broadcast_to(basis[bones], local.shape).copy()
    for row, bone in enumerate(bones):
        same = bones == bone
        turned[..., same, :, :] = turned[..., same, :, :] @ local[..., row:row + 1, :, :]
    return turned


def row_axes(freedoms, rows, axes):
    """(len(rows), 3) the world axes the rotation `rows` turn about (the body's)."""
    return FreedomAxes.of(axes).body[:, freedoms.axes[rows]].T


def rotated_basis(basis, world, freedoms, delta, axes):
    """A copy of `basis` with the increment's bone rotations composed on."""
    basis = basis.copy()
    rows = np.flatnonzero(delta[:len(freedoms.bones)])
    if len(rows):
        basis[freedoms.bones[rows]] = turned_bases(basis, world, freedoms, rows, delta[rows], axes)
    return basis


def apply_increment(model, basis, world, freedoms, delta, axes, rotated=None):
    """The pose (basis, world) after `delta` (freedoms.size,) from (basis, world). rotated: the
    basis with the increment's bone rotations already composed on, when the caller has it."""
    old_basis = basis
    basis = rotated_basis(basis, world, freedoms, delta, axes) if rotated is None else rotated.copy()
    axes = FreedomAxes.of(axes)
    count = len(freedoms.bones)
    rigid = np.eye(4)
    index = count
    if freedoms.translate:
        rigid[:3, 3] = axes.plane[:, 0] * delta[index] + axes.plane[:, 1] * delta[index + 1]
        index += 2
    if freedoms.depth:
        rigid[:3, 3] += axes.plane[:, 2] * delta[index]
        index += 1
    head = world[model.root_frames[0], :3, 3]
    for used, axis in ((freedoms.tilt, axes.body[:, 2]), (freedoms.yaw, axes.plane[:, 1])):
        if used:
            if delta[index]:
                turn = np.eye(4)
                turn[:3, :3] = axis_angle_matrix(axis, delta[index])
                turn[:3, 3] = head - turn[:3, :3] @ head
                rigid = rigid @ turn
            index += 1
    return _with_followers(model, old_basis, basis, world, rigid)


_IDENTITY = np.eye(4)
_IDENTITY.setflags(write=False)


def _with_followers(model, old_basis, basis, old_world, rigid):
    """Forward kinematics of the new basis with the world motion `rigid` applied above every
    Blender root; followers are carried by their tracker parent's motion (keeping any rotation
    of their own in `basis`)."""
    roots, followers = model.root_frames, model.followers
    if not (rigid == _IDENTITY).all():
        for k, root in enumerate(roots):
            if root not in followers:
                inverse = model.inverse_root_rest[k]
                basis[root] = inverse @ rigid @ np.linalg.inv(inverse) @ basis[root]
    world = forward_kinematics(model.skeleton, basis, root=model.armature_matrix)
    if len(followers):
        slot = {int(r): k for k, r in enumerate(roots)}
        parents = model.parents[followers]
        motion = world[parents] @ np.linalg.inv(old_world[parents])
        own = np.linalg.inv(old_basis[followers]) @ basis[followers]
        slots = [slot[int(f)] for f in followers]
        basis[followers] = model.inverse_root_rest[slots] @ motion @ old_world[followers] @ own
        world = forward_kinematics(model.skeleton, basis, root=model.armature_matrix)
    return basis, world


def point_jacobian(model, world, freedoms, axes, points, joints, coefficients, P):
    """(n, 2, N) derivative of the pixels of skinned points.

    points: (n, M, 3) each point's per-influence skinned position times its coefficient (the
    skin weight times the edge interpolation), joints (n, M) the influence bones, coefficients
    (n, M); their sums over M are the points' world positions. P: (3, 4) projection.
    """
    return SkinnedPoints(model, freedoms, joints, coefficients).jacobian(world, axes, points, P)


class SkinnedPoints:
    """Points with fixed influences (joints (n, M) and coefficients (n, M), as in point_jacobian):
    what their Jacobian needs that the pose does not change is taken once, since the fit moves
    one set of outline points through several poses."""

    def __init__(self, model, freedoms, joints, coefficients):
        self.model, self.freedoms = model, freedoms
        n, m = joints.shape
        count = len(model.parents)
        self.size = n * 3 * count
        # (point, axis, influence bone) of every entry of points (n, M, 3), flat
        self.cell = ((np.arange(n)[:, None, None] * 3 + np.arange(3)) * count + joints[:, :, None]).ravel()
        # each freedom's subtree sums its bones' influences, by one matrix product
        self.subtree = model.subtree[freedoms.bones].T.astype(np.float64)           # (J, R)
        mass = np.bincount((np.arange(n)[:, None] * count + joints).ravel(), coefficients.ravel(),
                           minlength=n * count).reshape(n, count)
        self.mass = mass @ self.subtree                                              # (n, R)

    def jacobian(self, world, axes, points, P, position=None):
        """(n, 2, N) derivative of the points' pixels at `points` (n, M, 3); position: their
        sums over M when the caller has them."""
        return np.stack(self.image_rates(world, axes, points, P, position), axis=1)

    def image_rates(self, world, axes, points, P, position=None):
        """The Jacobian's two rows apart, each (n, N) and contiguous: d pixel x, d pixel y (a
        fit weighs them per point, without the (n, 2, N) array's strides)."""
        model, freedoms = self.model, self.freedoms
        axes = FreedomAxes.of(axes)
        position = points.sum(axis=1) if position is None else position        # (n, 3)
        n, count = len(position), len(freedoms.bones)
        velocity = np.empty((n, freedoms.size, 3))    # each freedom's world velocity of each point
        if count:
            # per point the first moment of each freedom's subtree, less its mass times the head
            first = np.bincount(self.cell, points.ravel(), minlength=self.size).reshape(n * 3, -1) @ self.subtree
            heads = world.take(freedoms.bones, axis=0)[:, :3, 3]           # (R, 3)
            arm = first.reshape(n, 3, -1) - self.mass[:, None] * heads.T         # (n, 3, R)
            _cross_into(velocity[:, :count], axes.body[:, freedoms.axes], arm.transpose(1, 0, 2))
        column = count
        if freedoms.translate:
            velocity[:, column:column + 2] = axes.plane[:, :2].T
            column += 2
        if freedoms.depth:
            velocity[:, column] = axes.plane[:, 2]
            column += 1
        arm = position - world[model.root_frames[0], :3, 3]
        for used, axis in ((freedoms.tilt, axes.body[:, 2]), (freedoms.yaw, axes.plane[:, 1])):
            if used:
                _cross_into(velocity[:, column], axis, arm.T)
                column += 1
        homogeneous = position @ P[:, :3].T + P[:, 3]
        w = homogeneous[:, 2:]
        rate = (velocity.reshape(-1, 3) @ P[:, :3].T).reshape(velocity.shape)   # (n, N, 3)
        square = w ** 2
        return ((rate[:, :, 0] * w - homogeneous[:, 0:1] * rate[:, :, 2]) / square,
                (rate[:, :, 1] * w - homogeneous[:, 1:2] * rate[:, :, 2]) / square)


def _cross_into(out, a, b):
    """a x b for component-first arrays (3, ...), broadcast, written into out (..., 3): np.cross's
    products written out, without its per-call cost or a stacked copy."""
    out[..., 0] = a[1] * b[2] - a[2] * b[1]
    out[..., 1] = a[2] * b[0] - a[0] * b[2]
    out[..., 2] = a[0] * b[1] - a[1] * b[0]


class LimitTest:
    """Which bone rotations break their joint limits or a locked axis, against a start pose (a
    limit already broken at the start may only be approached, as in PoseState).

    The start's Euler angles are taken once: the fit tests every free bone several times a
    step, and the start is fixed for a whole solve. Bones of every Euler order go through one
    'XYZ' conversion: a bone's rotation seen with its axes permuted into its order is an 'XYZ'
    rotation (by the opposite angles for an odd permutation): the angles come out bit for bit,
    the rotations rebuilt from them to rounding (1e-16; the products' terms come in another
    order)."""

    def __init__(self, model, start_basis):
        skeleton = model.skeleton
        self.free = skeleton.free_axes
        self.low, self.high = skeleton.limits[:, :, 0], skeleton.limits[:, :, 1]
        self.checked = ~self.free.all(axis=1) | np.isfinite(self.low).any(axis=1) | np.isfinite(self.high).any(axis=1)
        self.hinged = self.checked & ~self.free.all(axis=1)      # a locked axis and a free one
        # per bone: P maps its order's first, second, third axis to x, y, z; sign -1 when odd
        axes = np.array([[AXES.index(letter) for letter in order] for order in skeleton.euler_orders])
        self.permutation = np.zeros((len(axes), 3, 3))
        self.permutation[np.arange(len(axes))[:, None], np.arange(3), axes] = 1.0
        self.sign = np.linalg.det(self.permutation)[:, None]
        self.start = np.zeros((len(self.free), 3))
        rows = np.flatnonzero(self.checked)
        self.start[rows] = self._euler(_unit(start_basis[rows, :3, :3]), rows)
        # what each bone's angles may exceed their limits by: as much as at the start
        self.allowed = (np.maximum(self.low - self.start, 0) + np.maximum(self.start - self.high, 0)) + 1e-12
        self.locked = ~self.free

    def _euler(self, rotations, bones):
        """Euler angles (..., 3) of the bones' rotations (..., len(bones), 3, 3) in their orders."""
        permutation = self.permutation.take(bones, axis=0)
        canonical = permutation @ rotations @ np.swapaxes(permutation, -1, -2)
        return self.sign.take(bones, axis=0) * (np.swapaxes(permutation, -1, -2) @ matrix_to_euler(canonical, "XYZ")[..., None])[..., 0]

    def _rotation(self, angles, bones):
        """Inverse of _euler."""
        permutation = self.permutation.take(bones, axis=0)
        canonical = euler_to_matrix(self.sign.take(bones, axis=0) * (permutation @ angles[..., None])[..., 0], "XYZ")
        return np.swapaxes(permutation, -1, -2) @ canonical @ permutation

    def held(self, bases, bones):
        """`bases` (..., len(bones), 4, 4) with each bone's locked Euler angles put back to the
        start's, the free ones as turned (a bone's scale columns kept). The fit turns bones about
        subject axes, and a hinge (an ASF knee or elbow: rz alone) lies only nearly along one (the
        body yawed, the Subject Plane a little off the rig's): unheld, every such turn moved a
        locked axis and was refused, so the hinges never bent."""
        bones = np.asarray(bones, np.int64)
        hinged = self.hinged[bones]
        if not hinged.any():
            return bases
        bases = np.array(bases, np.float64)
        columns = np.flatnonzero(hinged)
        chosen = bones[columns]
        part = bases[..., columns, :3, :3]
        scale = _column_norms(part)
        angles = np.where(self.free.take(chosen, axis=0), self._euler(part / scale, chosen),
                          self.start.take(chosen, axis=0))
        bases[..., columns, :3, :3] = self._rotation(angles, chosen) * scale
        return bases

    def violations(self, bases, bones):
        """(len(bones),) True where a bone's basis (`bases` (len(bones), 4, 4)) breaks a limit."""
        bones = np.asarray(bones, np.int64)
        bad = np.zeros(len(bones), bool)
        rows = np.flatnonzero(self.checked[bones])
        chosen = bones[rows]
        after = self._euler(_unit(bases.take(rows, axis=0)[:, :3, :3]), chosen)
        low, high = self.low.take(chosen, axis=0), self.high.take(chosen, axis=0)
        breaks = ((np.abs(after - self.start.take(chosen, axis=0)) > 1e-9) & self.locked.take(chosen, axis=0)
                  | ((np.maximum(low - after, 0) + np.maximum(after - high, 0)) > self.allowed.take(chosen, axis=0)))
        # any of the three axes, without a reduction over short rows
        bad[rows] = breaks[:, 0] | breaks[:, 1] | breaks[:, 2]
        return bad


def _unit(rotation):
    """Rotation part of (..., 3, 3) matrices whose columns may carry a bone scale."""
    return rotation / _column_norms(rotation)


def _column_norms(matrices):
    """(..., 1, 3) column lengths of (..., 3, 3) matrices: np.linalg.norm(axis=-2)'s arithmetic
    (the same reduction) without its per-call checks."""
    return np.sqrt(np.add.reduce(matrices * matrices, axis=-2, keepdims=True))
