"""Similarity alignment of point sets (Umeyama 1991): a solve is only defined up to scale,
rotation and translation, so solved and true camera paths are compared after this alignment."""

import numpy as np

from .errors import InputError


def similarity_fit(source, target):
    """Scale s, rotation R (3x3) and translation t minimising sum |target - (s R source + t)|^2.

    source, target: (N, 3) corresponding points, N >= 3 and not all on one line.
    """
    src = np.asarray(source, dtype=float).reshape(-1, 3)
    dst = np.asarray(target, dtype=float).reshape(-1, 3)
    if len(src) != len(dst) or len(src) < 3:
        raise InputError(f"similarity alignment needs >= 3 matching points, got {len(src)} and {len(dst)}")
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - mu_s, dst - mu_d
    var_s = (a * a).sum() / len(src)
    if var_s <= 0.0:
        raise InputError("similarity alignment: the source points all coincide")
    u, sing, vt = np.linalg.svd(b.T @ a / len(src))
    sign = np.ones(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[2] = -1.0  # keep a proper rotation, never a reflection
    rotation = u @ np.diag(sign) @ vt
    scale = float((sing * sign).sum() / var_s)
    translation = mu_d - scale * rotation @ mu_s
    return scale, rotation, translation


def apply_similarity(scale, rotation, translation, points):
    """(N, 3) points mapped by s R p + t."""
    return scale * np.asarray(points, dtype=float).reshape(-1, 3) @ np.asarray(rotation).T + translation
