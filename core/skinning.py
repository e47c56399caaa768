"""Linear blend skinning, as Blender's Armature modifier computes it.

Weights are a padded sparse vertex x joint matrix: `joints[v, k]` is the k-th bone of vertex v and
`weights[v, k]` its weight (0 in unused slots). Like Blender, each vertex's weights are divided by
their sum over deforming bones; a vertex with no weight on any deforming bone stays at rest.
"""

from dataclasses import dataclass

import numpy as np

from .errors import InputError


@dataclass
class SkinWeights:
    joints: np.ndarray    # (V, K) int bone indices
    weights: np.ndarray   # (V, K) float, >= 0

    def __post_init__(self):
        self.joints = np.asarray(self.joints, np.int64)
        self.weights = np.asarray(self.weights, np.float64)
        if self.joints.shape != self.weights.shape or self.joints.ndim != 2:
            raise InputError("skin weights: joints and weights must both be (vertices, influences)")
        if (self.weights < 0).any():
            raise InputError("skin weights must not be negative")

    @classmethod
    def from_dense(cls, dense, max_influences=None):
        """From a (V, J) dense matrix, keeping each vertex's largest weights."""
        dense = np.asarray(dense, np.float64)
        keep = dense.shape[1] if max_influences is None else min(max_influences, dense.shape[1])
        order = np.argsort(-dense, axis=1, kind="stable")[:, :keep]
        return cls(order, np.take_along_axis(dense, order, axis=1))

    def dense(self, bone_count):
        matrix = np.zeros((len(self.joints), bone_count))
        rows = np.repeat(np.arange(len(self.joints)), self.joints.shape[1])
        np.add.at(matrix, (rows, self.joints.ravel()), self.weights.ravel())
        return matrix

    def normalized(self, deform=None):
        """Weights divided by their per-vertex sum over deforming bones (Blender's rule)."""
        weights = self.weights.copy()
        if deform is not None:
            weights[~np.asarray(deform, bool)[self.joints]] = 0.0
        total = weights.sum(axis=1, keepdims=True)
        return np.divide(weights, total, out=np.zeros_like(weights), where=total > 0), total[:, 0] > 0


def skinning_matrices(skeleton, world):
    """world[i] @ inv(rest[i]): how each bone moves points from rest to pose (..., J, 4, 4)."""
    return world @ np.linalg.inv(skeleton.rest)


def linear_blend_skinning(rest_vertices, skin, matrices, deform=None):
    """Posed vertices (V, 3) from rest vertices (V, 3), weights and per-bone matrices (J, 4, 4).

    All coordinates are in armature space.
    """
    rest_vertices = np.asarray(rest_vertices, np.float64)
    if len(rest_vertices) != len(skin.joints):
        raise InputError(
            f"the mesh has {len(rest_vertices)} vertices but the skin weights cover {len(skin.joints)}"
        )
    weights, weighted = skin.normalized(deform)
    # the influences' matrices gathered as rows of one contiguous (..., 16) array (faster, the same sums)
    rows = np.ascontiguousarray(matrices, np.float64).reshape(len(matrices), 16)
    blended = np.einsum("vk,vki->vi", weights, rows.take(skin.joints, axis=0)).reshape(-1, 4, 4)  # (V, 4, 4)
    posed = np.einsum("vij,vj->vi", blended[:, :3, :3], rest_vertices) + blended[:, :3, 3]
    posed[~weighted] = rest_vertices[~weighted]
    return posed
