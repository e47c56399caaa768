"""The pose being tracked: Blender basis matrices and world bone matrices, kept in step.

The tracker only ever rotates one bone about an axis through its head, or translates the whole
model. Both are a rigid world motion of a subtree, so the world matrices are updated by one
left-multiplication and only the moved bone's basis changes (basis @ local rotation); every
other basis stays bit-identical, so a locked bone is exactly where it started. Each change
returns an undo record that restores the arrays exactly.
"""

import numpy as np

from .rotations import matrix_to_euler
from .skeleton import forward_kinematics


def axis_angle_matrix(axis, angle):
    """3x3 rotation by `angle` radians about the unit `axis` (Rodrigues)."""
    x, y, z = axis
    c, s = np.cos(angle), np.sin(angle)
    k = np.zeros((3, 3))       # filled in place: np.array of nested scalars is slow
    k[0, 1], k[0, 2], k[1, 0], k[1, 2], k[2, 0], k[2, 1] = -z, y, z, -x, -y, x
    return np.eye(3) + s * k + (1 - c) * (k @ k)


class PoseState:
    def __init__(self, model, basis):
        self.model = model
        self.basis = np.array(basis, np.float64)
        self.world = forward_kinematics(model.skeleton, self.basis, root=model.armature_matrix)
        skeleton = model.skeleton
        self._limited = ~skeleton.free_axes.all(axis=1) | np.isfinite(skeleton.limits).any(axis=(1, 2))
        self._root_slot = {int(r): k for k, r in enumerate(model.root_frames)}

    def skinning_matrices(self):
        return self.world @ self.model.inverse_rest

    def rotate(self, bone, axis, angle):
        """Rotate `bone` (and everything that moves with it) about the world `axis` through its
        head. Returns an undo record, or None (nothing changed) when a joint limit forbids it."""
        moved = self.model.subtree[bone]
        rotation = axis_angle_matrix(axis, angle)
        head = self.world[bone, :3, 3].copy()
        motion = np.eye(4)
        motion[:3, :3] = rotation
        motion[:3, 3] = head - rotation @ head
        frame = self.world[bone, :3, :3]
        frame = frame / np.linalg.norm(frame, axis=0)
        local = np.eye(4)
        local[:3, :3] = axis_angle_matrix(frame.T @ axis, angle)
        followers = [f for f in self.model.followers if moved[f]]
        undo = (bone, self.world[moved].copy(), self.basis[bone].copy(),
                [(f, self.basis[f].copy()) for f in followers], moved)
        before = self._euler(bone) if self._limited[bone] else None
        self.world[moved] = motion @ self.world[moved]
        self.basis[bone] = self.basis[bone] @ local
        for follower in followers:
            slot = self._root_slot[int(follower)]
            self.basis[follower] = self.model.inverse_root_rest[slot] @ self.world[follower]
        if before is not None and not self._within_limits(bone, before):
            self.restore(undo)
            return None
        return undo

    def translate(self, offset):
        """Move the whole model by a world offset (the root's translation). Returns an undo record."""
        offset = np.asarray(offset, np.float64)
        roots = self.model.root_frames
        undo = (None, self.world[:, :3, 3].copy(), self.basis[roots, :3, 3].copy())
        self.world[:, :3, 3] += offset
        self.basis[roots, :3, 3] += np.einsum("rij,j->ri", self.model.inverse_root_rest[:, :3, :3], offset)
        return undo

    def restore(self, undo):
        if undo[0] is None:
            _, positions, root_translations = undo
            self.world[:, :3, 3] = positions
            self.basis[self.model.root_frames, :3, 3] = root_translations
            return
        bone, world, basis, followers, moved = undo
        self.world[moved] = world
        self.basis[bone] = basis
        for follower, value in followers:
            self.basis[follower] = value

    def _euler(self, bone):
        rotation = self.basis[bone, :3, :3]
        rotation = rotation / np.linalg.norm(rotation, axis=0)
        return matrix_to_euler(rotation, self.model.skeleton.euler_orders[bone])

    def _within_limits(self, bone, before):
        """Limits and locked axes hold; a pose that starts outside a limit may move back in."""
        skeleton = self.model.skeleton
        after = self._euler(bone)
        locked = ~skeleton.free_axes[bone]
        if np.any(np.abs(after - before)[locked] > 1e-9):
            return False
        low, high = skeleton.limits[bone, :, 0], skeleton.limits[bone, :, 1]
        excess_before = np.maximum(low - before, 0) + np.maximum(before - high, 0)
        excess_after = np.maximum(low - after, 0) + np.maximum(after - high, 0)
        return bool(np.all(excess_after <= excess_before + 1e-12))
