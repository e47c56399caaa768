"""Rotation matrices and Euler angles, vectorized, in Blender's convention.

An order string lists axes in the order they are applied: 'XYZ' is Rz @ Ry @ Rx (X first), which
is what Blender's Euler 'XYZ' and Acclaim's `axis XYZ` / `dof rx ry rz` mean.
"""

import functools

import numpy as np

AXES = "XYZ"


def axis_rotation(axis, angles):
    """Rotations (..., 3, 3) by `angles` (...) about coordinate axis 0, 1 or 2."""
    angles = np.asarray(angles, np.float64)
    cos, sin = np.cos(angles), np.sin(angles)
    matrices = np.zeros(angles.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    matrices[..., axis, axis] = 1.0
    matrices[..., i, i] = cos
    matrices[..., j, j] = cos
    matrices[..., i, j] = -sin
    matrices[..., j, i] = sin
    return matrices


def euler_to_matrix(angles, order="XYZ"):
    """(..., 3) angles, angles[..., k] about axis k, applied in `order` -> (..., 3, 3)."""
    angles = np.asarray(angles, np.float64)
    result = np.broadcast_to(np.eye(3), angles.shape[:-1] + (3, 3)).copy()
    for letter in order:
        axis = AXES.index(letter)
        result = axis_rotation(axis, angles[..., axis]) @ result
    return result


def matrix_to_euler(matrices, order="XYZ"):
    """Inverse of euler_to_matrix for rotation matrices (..., 3, 3); angles[..., k] about axis k.

    With R = R_k(c) R_j(b) R_i(a) and p = +1 for a cyclic order (XYZ, YZX, ZXY), -1 otherwise:
    sin b = -p R[k,i], a = atan2(p R[k,j], R[k,k]), c = atan2(p R[j,i], R[i,i]); at gimbal lock
    a is set to 0 and c = atan2(-p R[i,j], R[j,j]).
    """
    matrices = np.asarray(matrices, np.float64)
    i, j, k, p = _order_axes(order)
    sin_b = np.minimum(np.maximum(-p * matrices[..., k, i], -1.0), 1.0)     # np.clip's values, faster
    regular = np.sqrt(np.maximum(0.0, 1.0 - sin_b ** 2)) > 1e-9
    angles = np.zeros(matrices.shape[:-2] + (3,))
    angles[..., j] = np.arcsin(sin_b)
    angles[..., i] = np.where(regular, np.arctan2(p * matrices[..., k, j], matrices[..., k, k]), 0.0)
    angles[..., k] = np.where(
        regular,
        np.arctan2(p * matrices[..., j, i], matrices[..., i, i]),
        np.arctan2(-p * matrices[..., i, j], matrices[..., j, j]),
    )
    return angles


@functools.lru_cache(maxsize=None)
def _order_axes(order):
    """An order's axes i, j, k (applied first to last) and p: +1 when cyclic, -1 otherwise."""
    i, j, k = (AXES.index(letter) for letter in order)
    return i, j, k, 1.0 if (j - i) % 3 == 1 else -1.0


def matrix_to_quaternion(matrices):
    """Unit quaternions (..., 4) as (w, x, y, z), Blender's order, with w >= 0."""
    m = np.asarray(matrices, np.float64)
    trace = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    candidates = np.stack([
        np.stack([1 + trace, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1),
        np.stack([m[..., 2, 1] - m[..., 1, 2], 1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2], m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0]], -1),
        np.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0], 1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2], m[..., 1, 2] + m[..., 2, 1]], -1),
        np.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1], 1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2]], -1),
    ], -2)
    # the candidate with the largest diagonal term is numerically safest
    diagonal = np.stack([trace, m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], -1)
    best = np.argmax(diagonal, axis=-1)
    quaternion = np.take_along_axis(candidates, best[..., None, None], axis=-2)[..., 0, :]
    quaternion /= np.linalg.norm(quaternion, axis=-1, keepdims=True)
    return quaternion * np.where(quaternion[..., :1] < 0, -1.0, 1.0)
