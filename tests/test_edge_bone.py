"""The edge-bone map (Step 4) on a small hand-built mesh whose answers follow from the rule."""

import numpy as np

from contour_mocap.core.edge_bone import edge_bones, max_weight_joints, mesh_edges, weld
from contour_mocap.core.skinning import SkinWeights

# bones: 0 is the root, 1 and 3 its children (depth 1), 2 the child of 1 (depth 2)
DEPTH = np.array([0, 1, 2, 1])
WEIGHTS = [
    {0: 1.0},                 # v0: m = 0
    {1: 0.95, 0: 0.05},       # v1: m = 1, its other weight 0.05
    {1: 0.8, 2: 0.2},         # v2: m = 1, other 0.2 (> 0.1)
    {2: 1.0},                 # v3: m = 2
    {3: 0.6, 0: 0.4},         # v4: m = 3
    {1: 0.92, 3: 0.08},       # v5: m = 1, other 0.08 (<= 0.1)
    {2: 0.9, 1: 0.1},         # v6: m = 2, other exactly 0.1 (not above it)
    {},                       # v7: no weight at all
]


def _skin():
    dense = np.zeros((len(WEIGHTS), 4))
    for v, row in enumerate(WEIGHTS):
        for joint, weight in row.items():
            dense[v, joint] = weight
    return SkinWeights.from_dense(dense, max_influences=2)


def test_max_weight_joint_per_vertex():
    best, _ = max_weight_joints(_skin())
    assert best.tolist() == [0, 1, 1, 2, 3, 1, 2, -1]


def test_edge_bone_rule():
    cases = {
        (0, 1): 0,   # m differ {0, 1}: 0 is higher
        (1, 2): 1,   # same m = 1, other weight 0.2 at v2 joins joint 2: {1, 2} -> 1
        (2, 3): 1,   # m differ {1, 2} -> 1
        (3, 4): 3,   # m differ {2, 3}: 3 (depth 1) is higher than 2 (depth 2)
        (1, 5): 1,   # same m = 1, others 0.05 and 0.08 are not above 0.1: alone
        (3, 6): 2,   # same m = 2, other exactly 0.1 is not above it: alone
        (5, 4): 1,   # m differ {1, 3}, same depth: the lower index
        (0, 7): 0,   # an unweighted vertex adds nothing
        (7, 7): -1,  # no weight on either end
    }
    edges = np.array(list(cases))
    assert edge_bones(edges, _skin(), DEPTH).tolist() == list(cases.values())


def test_threshold_is_a_parameter():
    # with a threshold of 0.05, v5's 0.08 on joint 3 joins m = 1: {1, 3} at equal depth -> 1 (index),
    # and v1-v0's pair is unchanged; with 0.25 the 0.2 at v2 no longer joins
    assert edge_bones(np.array([[1, 2]]), _skin(), DEPTH, second_weight_threshold=0.25).tolist() == [1]
    deeper = np.array([0, 2, 1, 1])   # make joint 2 the higher one
    assert edge_bones(np.array([[1, 2]]), _skin(), deeper).tolist() == [2]
    assert edge_bones(np.array([[1, 2]]), _skin(), deeper, second_weight_threshold=0.25).tolist() == [1]


def test_mesh_edges_faces_and_open_edges():
    # two triangles sharing the edge (1, 2), and vertex 4 a duplicate of vertex 2 at the same place
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0, 1, 0]], float)
    triangles = np.array([[0, 1, 2], [1, 3, 4]])
    edges, faces, open_edge = mesh_edges(triangles)
    assert len(edges) == 6 and open_edge.all()          # split at the duplicate: nothing shared
    welded = weld(vertices)[triangles]
    assert welded.tolist() == [[0, 1, 2], [1, 3, 2]]
    edges, faces, open_edge = mesh_edges(welded)
    shared = edges.tolist().index([1, 2])
    assert faces[shared].tolist() == [0, 1] and not open_edge[shared]
    assert open_edge.sum() == 4 and (faces[open_edge, 1] == -1).all()


def test_closed_and_oriented_tells_a_watertight_mesh_from_an_open_or_flipped_one():
    from contour_mocap.core.edge_bone import closed_and_oriented

    # a tetrahedron with every face wound the same way round (outward)
    tetra = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    edges, faces, open_edge = mesh_edges(tetra)
    assert closed_and_oriented(tetra, open_edge)
    flipped = tetra.copy()
    flipped[2] = flipped[2, ::-1]
    assert not closed_and_oriented(flipped, mesh_edges(flipped)[2])
    assert not closed_and_oriented(tetra[:3], mesh_edges(tetra[:3])[2])
