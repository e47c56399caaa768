"""The one bridge between Blender rigs and the core: armature + skinned mesh -> core arrays.

Everything is expressed in the armature's space (Blender's `matrix_local` of bones), which is the
space core.skeleton and core.skinning work in.
"""

import numpy as np

from ..core.components import NO_COMPONENT
from ..core.errors import InputError
from ..core.reference_model import ReferenceModel
from ..core.skeleton import Skeleton
from ..core.skinning import SkinWeights
from ..properties import COMPONENT_ITEMS


def _matrix(blender_matrix):
    return np.array(blender_matrix, dtype=np.float64)


def skeleton_from_armature(armature_object):
    """Skeleton with Blender's rest frames, rotation locks and Limit Rotation constraints."""
    bones = armature_object.data.bones
    if len(bones) == 0:
        raise InputError(f"armature {armature_object.name!r} has no bones")
    names = [bone.name for bone in bones]
    index = {name: i for i, name in enumerate(names)}
    pose_bones = armature_object.pose.bones
    free_axes = np.ones((len(names), 3), bool)
    limits = np.tile(np.array([-np.inf, np.inf]), (len(names), 3, 1))
    orders = []
    for i, name in enumerate(names):
        pose_bone = pose_bones[name]
        free_axes[i] = [not locked for locked in pose_bone.lock_rotation]
        mode = pose_bone.rotation_mode
        orders.append(mode if len(mode) == 3 else "XYZ")
        for constraint in pose_bone.constraints:
            if constraint.type == "LIMIT_ROTATION" and constraint.owner_space == "LOCAL" and not constraint.mute:
                for axis, letter in enumerate("xyz"):
                    if getattr(constraint, f"use_limit_{letter}"):
                        limits[i, axis] = (getattr(constraint, f"min_{letter}"), getattr(constraint, f"max_{letter}"))
    return Skeleton(
        names=names,
        parents=np.array([index[bone.parent.name] if bone.parent else -1 for bone in bones]),
        rest=np.stack([_matrix(bone.matrix_local) for bone in bones]),
        lengths=np.array([bone.length for bone in bones]),
        free_axes=free_axes,
        limits=limits,
        euler_orders=orders,
        deform=np.array([bone.use_deform for bone in bones]),
    )


def pose_basis(armature_object, skeleton):
    """The current pose of the armature as (J,4,4) basis matrices, in the skeleton's bone order."""
    pose_bones = armature_object.pose.bones
    return np.stack([_matrix(pose_bones[name].matrix_basis) for name in skeleton.names])


def mesh_to_armature(mesh_object, armature_object):
    """4x4 taking the mesh object's local coordinates into the armature's space."""
    return np.linalg.inv(_matrix(armature_object.matrix_world)) @ _matrix(mesh_object.matrix_world)


def mesh_vertices(mesh, transform=None):
    coords = np.empty(len(mesh.vertices) * 3)
    mesh.vertices.foreach_get("co", coords)
    coords = coords.reshape(-1, 3)
    if transform is not None:
        coords = coords @ transform[:3, :3].T + transform[:3, 3]
    return coords


def mesh_triangles(mesh):
    mesh.calc_loop_triangles()
    triangles = np.empty(len(mesh.loop_triangles) * 3, np.int64)
    mesh.loop_triangles.foreach_get("vertices", triangles)
    return triangles.reshape(-1, 3)


def skin_weights(mesh_object, bone_names):
    """Vertex groups named after `bone_names`, as padded sparse weights indexing that list; other
    groups are ignored (as Blender's Armature modifier ignores them)."""
    bone_names = list(bone_names)
    group_to_bone = {}
    for group in mesh_object.vertex_groups:
        if group.name in bone_names:
            group_to_bone[group.index] = bone_names.index(group.name)
    if not group_to_bone:
        raise InputError(f"mesh {mesh_object.name!r} has no vertex groups named after the armature's bones")
    rows = []
    for vertex in mesh_object.data.vertices:
        rows.append([(group_to_bone[g.group], g.weight) for g in vertex.groups if g.group in group_to_bone and g.weight > 0])
    width = max(1, max(len(row) for row in rows))
    joints = np.zeros((len(rows), width), np.int64)
    weights = np.zeros((len(rows), width))
    for v, row in enumerate(rows):
        for k, (bone, weight) in enumerate(row):
            joints[v, k] = bone
            weights[v, k] = weight
    return SkinWeights(joints, weights)


def skinned_meshes(armature_object):
    """The mesh objects an Armature modifier binds to this armature."""
    return [
        obj for obj in armature_object.children_recursive
        if obj.type == "MESH"
        and any(m.type == "ARMATURE" and m.object == armature_object for m in obj.modifiers)
    ]


def evaluated_vertices(mesh_object, depsgraph, transform=None):
    """The mesh's vertices after modifiers (Blender's skinning), optionally transformed."""
    evaluated = mesh_object.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        return mesh_vertices(mesh, transform)
    finally:
        evaluated.to_mesh_clear()


def create_skinned_mesh(context, name, vertices, triangles, armature_object):
    """A mesh object from arrays (armature space), parented to the armature with an Armature modifier."""
    import bpy

    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(vertices))
    mesh.vertices.foreach_set("co", np.asarray(vertices, np.float32).ravel())
    mesh.loops.add(len(triangles) * 3)
    mesh.loops.foreach_set("vertex_index", np.asarray(triangles, np.int32).ravel())
    mesh.polygons.add(len(triangles))
    mesh.polygons.foreach_set("loop_start", np.arange(0, len(triangles) * 3, 3, dtype=np.int32))
    mesh.polygons.foreach_set("loop_total", np.full(len(triangles), 3, np.int32))
    mesh.update()
    mesh.validate()
    obj = bpy.data.objects.new(name, mesh)
    context.collection.objects.link(obj)
    obj.parent = armature_object
    modifier = obj.modifiers.new("Armature", "ARMATURE")
    modifier.object = armature_object
    return obj


def set_vertex_groups(mesh_object, bone_names, skin):
    """Replace the mesh's vertex groups for `bone_names` with the padded weights `skin`."""
    for name in bone_names:
        group = mesh_object.vertex_groups.get(name)
        if group is not None:
            mesh_object.vertex_groups.remove(group)
    groups = {}
    for v, (joints, weights) in enumerate(zip(skin.joints, skin.weights)):
        for joint, weight in zip(joints, weights):
            if weight > 0:
                name = bone_names[joint]
                group = groups.get(name) or groups.setdefault(name, mesh_object.vertex_groups.new(name=name))
                group.add([v], float(weight), "REPLACE")


def rig_arrays(armature_object, mesh_object):
    """Skeleton, rest vertices (armature space), triangles and skin weights of a skinned mesh."""
    skeleton = skeleton_from_armature(armature_object)
    vertices = mesh_vertices(mesh_object.data, mesh_to_armature(mesh_object, armature_object))
    return skeleton, vertices, mesh_triangles(mesh_object.data), skin_weights(mesh_object, skeleton.names)


def reference_from_armature(armature_object):
    """The ReferenceModel of an armature set up by Make Reference Model, with the artist's edits
    to components, locked bones and symmetric pairs."""
    rig = getattr(armature_object, "contour_mocap_rig", None)
    if rig is None or not rig.is_reference or rig.mesh is None:
        raise InputError(f"{armature_object.name!r} is not a reference model yet: run Make Reference Model")
    skeleton, vertices, triangles, skin = rig_arrays(armature_object, rig.mesh)
    identifiers = [item[0] for item in COMPONENT_ITEMS]
    bones = armature_object.data.bones
    settings = [bones[name].contour_mocap for name in skeleton.names]
    components = np.array([identifiers.index(s.component) if s.component != "NONE" else NO_COMPONENT for s in settings])
    skeleton.locked = np.array([s.locked for s in settings])
    lookup = {name: i for i, name in enumerate(skeleton.names)}
    skeleton.mirror = np.array([lookup.get(s.mirror, -1) for s in settings])
    return ReferenceModel(skeleton, vertices, triangles, skin, components)


def play_action(armature_object, action_name):
    """Make the armature play one of the file's actions (action and its first slot); returns it."""
    import bpy

    action = bpy.data.actions.get(action_name)
    if action is None:
        raise InputError(f"there is no action {action_name!r}; the file has "
                         f"{sorted(a.name for a in bpy.data.actions)}")
    animation = armature_object.animation_data or armature_object.animation_data_create()
    animation.action = action
    if action.slots:
        animation.action_slot = action.slots[0]
    return action
