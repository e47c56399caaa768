"""Optional smoothing of finished keys that never moves a key the artist set.

Filter: a zero-lag Gaussian (symmetric kernel, so no delay) on each bone's rotation as a
rotation vector relative to a reference frame, and on its translation. Rotations are unwrapped
frame to frame (each rotation vector's quaternion is sign-aligned with its neighbour's), so a
bone turning past 180 degrees is not averaged the wrong way round. Fixed frames are hard
constraints: the smoothed curve is the Gaussian of (signal - c) + c where c is the piecewise-
linear interpolation of the signal's values at the fixed frames, then the fixed frames are
copied back bit for bit. Near a fixed key the correction fades linearly to zero, so the curve
passes through the artist's keys without a kink.
"""

import numpy as np

from .errors import InputError
from .rotations import matrix_to_quaternion


def _quaternion_matrices(q):
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def _log(q):
    """Rotation vectors of unit quaternions (..., 4)."""
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2 * np.arctan2(s, q[..., :1])
    return np.where(s > 1e-12, v / np.maximum(s, 1e-300) * angle, 2 * v)


def _exp(r):
    angle = np.linalg.norm(r, axis=-1, keepdims=True)
    half = angle / 2
    scale = np.where(angle > 1e-12, np.sin(half) / np.maximum(angle, 1e-300), 0.5)
    return np.concatenate([np.cos(half), r * scale], axis=-1)


def _multiply(a, b):
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], -1)


def _conjugate(q):
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _gaussian(signal, sigma):
    """Zero-lag Gaussian along axis 0 with mirrored ends (no pull towards zero at the ends)."""
    radius = int(np.ceil(3 * sigma))
    if radius == 0:
        return signal.copy()
    offsets = np.arange(-radius, radius + 1)
    kernel = np.exp(-0.5 * (offsets / sigma) ** 2)
    kernel /= kernel.sum()
    count = len(signal)
    index = np.abs(np.arange(count)[:, None] + offsets[None])
    index = np.where(index >= count, 2 * (count - 1) - index, index)
    index = np.clip(index, 0, count - 1)
    return np.einsum("fk,fk...->f...", np.broadcast_to(kernel, index.shape), signal[index])


def _anchor_curve(signal, fixed):
    """Piecewise-linear interpolation of signal at the fixed frames (constant beyond them)."""
    frames = np.flatnonzero(fixed)
    flat = signal.reshape(len(signal), -1)
    out = np.empty_like(flat)
    for column in range(flat.shape[1]):
        out[:, column] = np.interp(np.arange(len(signal)), frames, flat[frames, column])
    return out.reshape(signal.shape)


def smooth_poses(basis, fixed=None, sigma=1.5):
    """Smoothed copies of per-frame poses (F, J, 4, 4) Blender basis matrices.

    fixed: (F,) bool, frames that must not move (artist keys): returned bit for bit. sigma: the
    Gaussian's width in frames. Scale in a basis is kept per frame (it is never smoothed).
    """
    basis = np.asarray(basis, np.float64)
    if basis.ndim != 4 or basis.shape[-2:] != (4, 4):
        raise InputError("poses must be (frames, bones, 4, 4) basis matrices")
    if sigma < 0:
        raise InputError("the smoothing width must not be negative")
    count = len(basis)
    fixed = np.zeros(count, bool) if fixed is None else np.asarray(fixed, bool)
    if fixed.shape != (count,):
        raise InputError("the fixed-frame mask must have one entry per frame")
    if count < 3 or sigma == 0:
        return basis.copy()
    linear = basis[..., :3, :3]
    scale = np.linalg.norm(linear, axis=-2)                         # (F, J, 3) column norms
    q = matrix_to_quaternion(linear / scale[..., None, :])          # (F, J, 4)
    for f in range(1, count):
        flip = (q[f] * q[f - 1]).sum(-1) < 0
        q[f, flip] *= -1
    reference = q[count // 2]
    relative = _log(_multiply(_conjugate(reference)[None], q))      # (F, J, 3)
    signal = np.concatenate([relative, basis[..., :3, 3]], axis=-1)   # (F, J, 6)
    if fixed.any():
        anchor = _anchor_curve(signal, fixed)
        smoothed = _gaussian(signal - anchor, sigma) * _fade(fixed, sigma)[:, None, None] + anchor
    else:
        smoothed = _gaussian(signal, sigma)
    rotation = _quaternion_matrices(_multiply(reference[None], _exp(smoothed[..., :3])))
    out = basis.copy()
    out[..., :3, :3] = rotation * scale[..., None, :]
    out[..., :3, 3] = smoothed[..., 3:]
    out[fixed] = basis[fixed]
    return out


def _fade(fixed, sigma):
    """(F,) 0 at fixed frames rising linearly to 1 over ~2 sigma frames away from them."""
    frames = np.flatnonzero(fixed)
    distance = np.abs(np.arange(len(fixed))[:, None] - frames[None]).min(axis=1)
    return np.clip(distance / max(2.0 * sigma, 1.0), 0.0, 1.0)
