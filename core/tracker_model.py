"""Everything the tracker precomputes about a rigged model once: components, the hierarchy it
steps in, the edge-bone map, silhouette adjacency and the translation triangles.

The tracker's hierarchy is the skeleton's, except that a root outside the main tree carrying skin
(the Quaternius rigs' IK foot bones, which hold the paws) becomes a *follower* of the nearest
main-tree bone of its component: it moves rigidly with that bone's subtree, so rotating a lower
leg carries the paw. Its Blender basis is recomputed from the result, so the pose stays exactly
what Blender displays.
"""

from dataclasses import dataclass

import numpy as np

from .components import NO_COMPONENT, TORSO, assign_components
from .edge_bone import SECOND_WEIGHT_THRESHOLD, closed_and_oriented, edge_bones, max_weight_joints, mesh_edges, weld
from .errors import InputError
from .skeleton import joint_positions


@dataclass
class TranslationTriangles:
    """The paper's translation triangles. Corners are either mesh vertices (moving with the
    skin) or points attached rigidly to bones (what an artist marks on the skeleton)."""

    vertices: np.ndarray = None   # (T, 3) mesh vertex of each corner
    bones: np.ndarray = None      # (T, 3) bone of each corner
    local: np.ndarray = None      # (T, 3, 4) homogeneous corner in its bone's rest frame

    @classmethod
    def from_rest_points(cls, skeleton, bones, points):
        """Corners given in armature rest space (T, 3, 3), each attached to bones (T, 3)."""
        bones = np.asarray(bones, np.int64).reshape(-1, 3)
        points = np.asarray(points, np.float64).reshape(-1, 3, 3)
        homogeneous = np.concatenate([points, np.ones(points.shape[:2] + (1,))], axis=2)
        local = np.einsum("tcij,tcj->tci", np.linalg.inv(skeleton.rest)[bones], homogeneous)
        return cls(bones=bones, local=local)

    def corners(self, world_matrices, skinned_vertices):
        """(T, 3, 3) world corners, from bone world matrices (J, 4, 4) or, for vertex corners,
        a callable returning the skinned positions of the vertices it is given."""
        if self.vertices is not None:
            return skinned_vertices(self.vertices.ravel()).reshape(-1, 3, 3)
        return np.einsum("tcij,tcj->tci", world_matrices[self.bones], self.local)[..., :3]


@dataclass
class TrackerModel:
    skeleton: object
    rest_vertices: np.ndarray     # (V, 3) armature space
    skin: object                  # SkinWeights
    triangles: np.ndarray         # (F, 3)
    armature_matrix: np.ndarray   # (4, 4) world from armature
    components: np.ndarray        # (J,) component per bone
    parents: np.ndarray           # (J,) the tracker's hierarchy (followers re-parented)
    depth: np.ndarray             # (J,) depth in it
    followers: np.ndarray         # (F,) Blender roots that move with another bone
    subtree: np.ndarray           # (J, J) bool: subtree[i, j] = j moves when i rotates
    fallback_child: np.ndarray    # (J,) the child bone tried by Eq. 1's fallback, -1 if none
    edges: np.ndarray             # (E, 2)
    edge_faces: np.ndarray        # (E, 2)
    open_edge: np.ndarray         # (E,) bool
    edge_bone: np.ndarray         # (E,) the edge-bone map
    weights: np.ndarray           # (V, K) normalized over deforming bones
    influences: np.ndarray        # (J, J) bool: influences[b, j] = bone b's edges have weight on j
    affected: np.ndarray          # (J, J) bool: affected[k, b] = bone b's contour error changes when k rotates
    translation_triangles: TranslationTriangles
    inverse_rest: np.ndarray      # (J, 4, 4)
    root_frames: np.ndarray       # (R,) Blender roots
    inverse_root_rest: np.ndarray  # (R, 4, 4) inv(armature_matrix @ rest[root])
    closed: bool = False          # closed, consistently oriented mesh: one facing covers the silhouette


def build_tracker_model(skeleton, rest_vertices, skin, triangles, *, armature_matrix=None, components=None,
                        component_overrides=None, translation_triangles=None,
                        second_weight_threshold=SECOND_WEIGHT_THRESHOLD):
    rest_vertices = np.asarray(rest_vertices, np.float64)
    triangles = np.asarray(triangles, np.int64)
    if len(rest_vertices) != len(skin.joints):
        raise InputError(f"the mesh has {len(rest_vertices)} vertices but the skin weights cover {len(skin.joints)}")
    if triangles.size == 0:
        raise InputError("the mesh has no faces: there is no silhouette to track")
    count = len(skeleton)
    armature_matrix = np.eye(4) if armature_matrix is None else np.asarray(armature_matrix, np.float64)
    weights, weighted_vertex = skin.normalized(skeleton.deform)
    weighted = np.zeros(count, bool)
    weighted[skin.joints[weights > 0]] = True
    heads, tails = joint_positions(skeleton, skeleton.rest)
    if components is None:
        components = assign_components(skeleton.names, skeleton.parents, deform=skeleton.deform, weighted=weighted,
                                       heads=heads, tails=tails, overrides=component_overrides)
    components = np.asarray(components, np.int64)
    parents, followers = _tracking_hierarchy(skeleton, components, heads, tails)
    depth = _depth(parents)
    subtree = _subtree(parents)
    welded = weld(rest_vertices)[triangles]
    edges, faces, open_edge = mesh_edges(welded)
    bones = edge_bones(edges, skin, depth, skeleton.deform, second_weight_threshold)
    influences = np.zeros((count, count), bool)
    for column in range(skin.joints.shape[1]):
        for end in (0, 1):
            vertex = edges[:, end]
            has = (bones >= 0) & (weights[vertex, column] > 0)
            influences[bones[has], skin.joints[vertex[has], column]] = True
    if translation_triangles is None:
        translation_triangles = default_translation_triangles(skeleton, rest_vertices, skin, components, triangles)
    fallback = _fallback_children(parents, components, skeleton.lengths)
    affected = subtree | (subtree.astype(np.int64) @ influences.T.astype(np.int64) > 0)
    has_child = fallback >= 0
    affected[:, has_child] |= subtree[:, fallback[has_child]]
    roots = np.flatnonzero(skeleton.parents < 0)
    return TrackerModel(
        skeleton=skeleton, rest_vertices=rest_vertices, skin=skin, triangles=triangles,
        armature_matrix=armature_matrix, components=components, parents=parents, depth=depth,
        followers=followers, subtree=subtree,
        fallback_child=fallback, affected=affected,
        edges=edges, edge_faces=faces, open_edge=open_edge, edge_bone=bones, weights=weights,
        influences=influences, translation_triangles=translation_triangles,
        inverse_rest=np.linalg.inv(skeleton.rest), root_frames=roots,
        inverse_root_rest=np.linalg.inv(armature_matrix @ skeleton.rest[roots]),
        closed=closed_and_oriented(welded, open_edge),
    )


def _tracking_hierarchy(skeleton, components, heads, tails):
    parents = skeleton.parents.copy()
    count = len(parents)
    tree_of = np.arange(count)
    for bones in skeleton.levels:
        inner = parents[bones] >= 0
        tree_of[bones[inner]] = tree_of[parents[bones[inner]]]
    torso = np.flatnonzero(components == TORSO)
    if not len(torso):
        return parents, np.zeros(0, np.int64)
    main = tree_of[torso[0]]
    followers = []
    for root in np.flatnonzero(skeleton.parents < 0):
        if tree_of[root] == main or components[root] == NO_COMPONENT:
            continue
        candidates = np.flatnonzero((tree_of == main) & (components == components[root]))
        if not len(candidates):
            candidates = np.flatnonzero((tree_of == main) & (components != NO_COMPONENT))
        axis = tails[candidates] - heads[candidates]
        u = np.clip(((heads[root] - heads[candidates]) * axis).sum(1) / np.maximum((axis * axis).sum(1), 1e-30), 0, 1)
        distance = np.linalg.norm(heads[candidates] + u[:, None] * axis - heads[root], axis=1)
        parents[root] = candidates[int(np.argmin(distance))]
        followers.append(root)
    return parents, np.array(followers, np.int64)


def _depth(parents):
    depth = np.zeros(len(parents), np.int64)
    for bone in range(len(parents)):
        node, steps = bone, 0
        while parents[node] >= 0:
            node = parents[node]
            steps += 1
        depth[bone] = steps
    return depth


def _subtree(parents):
    count = len(parents)
    subtree = np.eye(count, dtype=bool)
    for bone in range(count):
        node = parents[bone]
        while node >= 0:
            subtree[node, bone] = True
            node = parents[node]
    return subtree


def _fallback_children(parents, components, lengths):
    """The child in the same component continuing the bone (the longest one)."""
    fallback = np.full(len(parents), -1, np.int64)
    for bone in range(len(parents)):
        children = np.flatnonzero((parents == bone) & (components == components[bone]))
        if len(children):
            fallback[bone] = children[np.argmax(lengths[children])]
    return fallback


def default_translation_triangles(skeleton, rest_vertices, skin, components, triangles):
    """Without artist triangles: the mesh faces whose three vertices are all moved most by torso
    bones, their corners moving with the skin. Their union is the torso's body without legs, head
    and tail, and its outline is the model's own, so a shift along x shows at once as area
    outside the mask (triangles deep inside the body would not react until they left it)."""
    best, _ = max_weight_joints(skin, skeleton.deform)
    corner_bones = best[triangles]
    torso = (corner_bones >= 0) & (components[np.maximum(corner_bones, 0)] == TORSO)
    faces = np.flatnonzero(torso.all(axis=1))
    if not len(faces):
        raise InputError("no translation triangles: no mesh face is moved by the torso bones")
    return TranslationTriangles(vertices=triangles[faces])
