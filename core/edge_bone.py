"""The paper's edge-bone map (Step 4): which bone mainly moves each mesh edge.

For an edge (v1, v2): m(v) is the joint of largest weight at v. If m(v1) != m(v2) the pair is
{m(v1), m(v2)}; otherwise, of the two vertices' other weights, the largest joins m if it exceeds
`second_weight_threshold` (0.1 in the paper), else the edge belongs to m alone. The pair is ordered
so the joint higher in the hierarchy comes first, and the edge belongs to the bone starting there.

In Blender terms a weight "joint" is a bone (a vertex group moves its vertices about that bone's
head), and the bone starting at joint j is bone j itself, so the edge's bone is simply the higher
of the pair: smaller depth, ties broken by the lower index, so the map is deterministic.
"""

import numpy as np

SECOND_WEIGHT_THRESHOLD = 0.1


def weld(vertices, tolerance=1e-6):
    """(V,) the first vertex at each position: exporters split vertices along UV seams and
    sharp edges (the Quaternius meshes are nearly a triangle soup), which would make every edge
    a border. Positions closer than `tolerance` times the model's size count as one."""
    vertices = np.asarray(vertices, np.float64)
    size = max(float(np.ptp(vertices, axis=0).max()), 1e-12) if len(vertices) else 1.0
    keys = np.round(vertices / (tolerance * size)).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    return first[inverse.ravel()]


def mesh_edges(triangles):
    """Unique undirected edges of a triangle mesh and the faces beside them (weld the
    triangles' vertices first where the mesh is split).

    Returns edges (E, 2) with v1 < v2, faces (E, 2) (the second is -1 on a border edge), and
    `open_edge` (E,) True for border and non-manifold edges (always candidates for the outline).
    """
    triangles = np.asarray(triangles, np.int64)
    corners = triangles[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    corners.sort(axis=1)
    face_of = np.repeat(np.arange(len(triangles)), 3)
    keys = corners[:, 0] * (corners.max() + 1) + corners[:, 1]
    order = np.argsort(keys, kind="stable")
    keys, face_of, corners = keys[order], face_of[order], corners[order]
    first = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
    uses = np.diff(np.r_[first, len(keys)])
    edges = corners[first]
    faces = np.full((len(edges), 2), -1, np.int64)
    faces[:, 0] = face_of[first]
    second = uses >= 2
    faces[second, 1] = face_of[first[second] + 1]
    return edges, faces, uses != 2


def closed_and_oriented(triangles, open_edge):
    """True when the (welded) mesh is closed and every edge is walked both ways by its two faces:
    then each covered pixel is covered by triangles of both facings (a ray through it enters and
    leaves the surface), which lets a rasterizer draw one facing only."""
    if np.asarray(open_edge).any():
        return False
    triangles = np.asarray(triangles, np.int64)
    directed = triangles[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    keys = directed[:, 0] * (directed.max() + 1) + directed[:, 1]
    return len(np.unique(keys)) == len(keys)


def max_weight_joints(skin, deform=None):
    """(V,) the bone of largest (normalized) weight per vertex, -1 for a vertex with none,
    and (V, K) the normalized weights."""
    weights, weighted = skin.normalized(deform)
    best = np.argmax(weights, axis=1)
    joints = np.take_along_axis(skin.joints, best[:, None], axis=1)[:, 0]
    return np.where(weighted, joints, -1), weights


def edge_bones(edges, skin, depth, deform=None, second_weight_threshold=SECOND_WEIGHT_THRESHOLD):
    """(E,) the bone each edge belongs to (-1 when neither vertex is weighted).

    depth (J,): each bone's depth in the hierarchy the tracker uses (root = 0).
    """
    edges = np.asarray(edges, np.int64)
    depth = np.asarray(depth, np.int64)
    best, weights = max_weight_joints(skin, deform)
    m1, m2 = best[edges[:, 0]], best[edges[:, 1]]
    # the largest weight, at either vertex, of a joint other than m (used where m1 == m2)
    joints = np.concatenate([skin.joints[edges[:, 0]], skin.joints[edges[:, 1]]], axis=1)
    other = np.concatenate([weights[edges[:, 0]], weights[edges[:, 1]]], axis=1)
    other = np.where(joints == m1[:, None], 0.0, other)
    k = np.argmax(other, axis=1)
    second_joint = np.take_along_axis(joints, k[:, None], axis=1)[:, 0]
    second_weight = np.take_along_axis(other, k[:, None], axis=1)[:, 0]
    same = m1 == m2
    partner = np.where(same, np.where(second_weight > second_weight_threshold, second_joint, m1), m2)
    # an unweighted vertex contributes nothing: the edge belongs to the other vertex's joint
    a = np.where(m1 < 0, partner, m1)
    b = np.where(partner < 0, a, partner)
    big = np.iinfo(np.int64).max // 4
    rank_a = np.where(a >= 0, depth[np.maximum(a, 0)] * (len(depth) + 1) + a, big)
    rank_b = np.where(b >= 0, depth[np.maximum(b, 0)] * (len(depth) + 1) + b, big)
    return np.where(rank_a <= rank_b, a, b)
