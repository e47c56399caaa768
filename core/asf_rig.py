"""From an Acclaim skeleton and motion to Blender-style bones and poses, and back.

Acclaim kinematics (CMU's reading): bone i's motion M_i (its dof rotations, first listed applied
first) acts in the bone's axis frame C_i, so its global rotation is G_i = G_parent C_i M_i C_i^T,
it starts where its parent ends and ends at start + G_i direction_i length_i. The root's C is its
`orientation` and it also translates.

In Blender a bone's rest frame must have +Y along the bone. When the direction lies along a signed
axis of C (true of CMU and endorphin files), the rest frame is R_b = C P for a signed permutation
P, so each dof maps to exactly one Blender Euler channel (with a sign) and rotation locks and
limits carry over exactly. Otherwise the bone keeps a quaternion pose and its limits stay in the
core only. A synthetic `root` bone carries the root's translation and rotation.
"""

from dataclasses import dataclass

import numpy as np

from .amc import AmcMotion
from .asf import AsfBone, AsfSkeleton
from .errors import InputError
from .rotations import AXES, euler_to_matrix, matrix_to_euler
from .skeleton import Skeleton, locked_by_name

ROOT = "root"
INCHES = 0.0254
ALIGNED = 1.0 - 1e-6
MIN_LENGTH = 1e-3   # metres: Blender deletes zero-length bones; the core uses the same stand-in


@dataclass
class BoneChannels:
    """How one ASF bone's dof values become its Blender pose channels."""
    axis_frame: np.ndarray      # (3,3) C: ASF axis frame in the global frame
    permutation: np.ndarray     # (3,3) P with R_b = C P, or None when not aligned
    rotation_dof: list          # C-frame axis index of each rotation dof, in file order
    rotation_columns: list      # index of each rotation dof among the bone's AMC values
    euler_order: str            # Blender rotation mode ('QUATERNION' when not aligned)
    euler_targets: list         # per rotation dof: (Blender Euler index, sign)
    translation_columns: list   # (AMC value index, C-frame axis) of tx/ty/tz dofs


@dataclass
class AsfRig:
    skeleton: Skeleton          # bone 0 is the synthetic root
    channels: list              # BoneChannels per bone, skeleton order
    metres_per_unit: float
    asf: AsfSkeleton


def cmu_metres_per_unit(asf):
    """CMU's documented rule: metres = file length * 0.0254 / (:units length)."""
    return INCHES / float(asf.units.get("length", 1.0))


def _signed_permutation(axis_frame, direction):
    local = axis_frame.T @ direction
    k = int(np.argmax(np.abs(local)))
    if abs(local[k]) < ALIGNED:
        return None
    y = np.zeros(3)
    y[k] = np.sign(local[k])
    x = np.zeros(3)
    x[(k + 1) % 3] = 1.0
    return np.column_stack([x, y, np.cross(x, y)])


def _bone_frame(direction):
    """A rest rotation with +Y along `direction` (for bones whose axis frame does not align)."""
    y = direction / np.linalg.norm(direction)
    helper = np.array([0.0, 0.0, 1.0]) if abs(y[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(y, helper)
    x /= np.linalg.norm(x)
    return np.column_stack([x, y, np.cross(x, y)])


def _channels(axis_frame, dof, permutation):
    rotation = [(column, AXES.index(token[1].upper())) for column, token in enumerate(dof) if token in ("rx", "ry", "rz")]
    translation = [(column, AXES.index(token[1].upper())) for column, token in enumerate(dof) if token in ("tx", "ty", "tz")]
    if permutation is None:
        return BoneChannels(axis_frame, None, [a for _, a in rotation], [c for c, _ in rotation], "QUATERNION", [], translation)
    targets = []
    for _, axis in rotation:
        row = permutation[axis]
        target = int(np.flatnonzero(row)[0])
        targets.append((target, float(row[target])))
    used = [t for t, _ in targets]
    order = "".join(AXES[t] for t in used + [a for a in range(3) if a not in used])
    return BoneChannels(axis_frame, permutation, [a for _, a in rotation], [c for c, _ in rotation], order, targets, translation)


def asf_rig(asf, metres_per_unit=None, root_length=None):
    """The Blender-style skeleton of an ASF file (metres) and the dof-to-channel maps."""
    scale = cmu_metres_per_unit(asf) if metres_per_unit is None else float(metres_per_unit)
    if not np.isfinite(scale) or scale <= 0:
        raise InputError(f"the length scale must be a positive number of metres per unit, not {scale}")
    bones = {bone.name: bone for bone in asf.bones}
    order = [ROOT]
    for name in order:                       # breadth-first from the root: parents come first
        order.extend(asf.hierarchy.get(name, []))
    missing = [bone.name for bone in asf.bones if bone.name not in order]
    if missing:
        raise InputError(f"bones not reachable from the root in :hierarchy: {', '.join(missing)}")
    index = {name: i for i, name in enumerate(order)}
    parents = np.full(len(order), -1)
    for parent, children in asf.hierarchy.items():
        for child in children:
            parents[index[child]] = index[parent]
    lengths_metres = [bones[n].length * scale for n in order[1:]]
    positive = [value for value in lengths_metres if value > 0]
    root_len = root_length or 0.25 * (float(np.median(positive)) if positive else 1.0)

    root_frame = euler_to_matrix(asf.root.orientation, asf.root.axis)
    root_dof = tuple(token for token in asf.root.order if token in ("rx", "ry", "rz", "tx", "ty", "tz"))
    rest = np.tile(np.eye(4), (len(order), 1, 1))
    rest[0, :3, :3] = root_frame
    rest[0, :3, 3] = asf.root.position * scale
    lengths = np.zeros(len(order))
    lengths[0] = root_len
    channels = [_channels(root_frame, root_dof, np.eye(3))]
    ends = {ROOT: rest[0, :3, 3]}
    for i, name in enumerate(order[1:], start=1):
        bone: AsfBone = bones[name]
        axis_frame = euler_to_matrix(bone.axis, bone.axis_order)
        direction = np.asarray(bone.direction, np.float64)
        norm = np.linalg.norm(direction)
        if norm == 0:
            raise InputError(f"bone {name!r} has a zero direction")
        direction = direction / norm
        permutation = _signed_permutation(axis_frame, direction)
        rest[i, :3, :3] = axis_frame @ permutation if permutation is not None else _bone_frame(direction)
        head = ends[order[parents[i]]]
        rest[i, :3, 3] = head
        lengths[i] = max(bone.length * scale, MIN_LENGTH)
        ends[name] = head + direction * bone.length * scale
        channels.append(_channels(axis_frame, bone.dof, permutation))

    free_axes = np.zeros((len(order), 3), bool)
    limits = np.tile(np.array([-np.inf, np.inf]), (len(order), 3, 1))
    for i, name in enumerate(order):
        bone_channels = channels[i]
        if bone_channels.permutation is None:
            free_axes[i] = len(bone_channels.rotation_dof) > 0
            continue
        file_limits = [] if i == 0 else bones[name].limits
        for k, (target, sign) in enumerate(bone_channels.euler_targets):
            free_axes[i, target] = True
            if file_limits:
                low, high = file_limits[bone_channels.rotation_columns[k]]
                limits[i, target] = sorted((sign * low, sign * high))
    locked = ~free_axes.any(axis=1) | locked_by_name(order)
    locked[0] = False
    skeleton = Skeleton(
        names=order, parents=parents, rest=rest, lengths=lengths, locked=locked,
        free_axes=free_axes, limits=limits, euler_orders=[c.euler_order if c.permutation is not None else "XYZ" for c in channels],
    )
    return AsfRig(skeleton, channels, scale, asf)


def _dof_rotation(values, bone_channels):
    """M (F,3,3): the dof rotations of one bone, first listed applied first."""
    result = np.broadcast_to(np.eye(3), (len(values), 3, 3)).copy()
    for axis, column in zip(bone_channels.rotation_dof, bone_channels.rotation_columns):
        angles = np.zeros((len(values), 3))
        angles[:, axis] = values[:, column]
        result = euler_to_matrix(angles, AXES[axis]) @ result
    return result


def _motion_values(rig, motion, name, width):
    values = motion.channels.get(name)
    if values is None:
        return np.zeros((len(motion.frame_numbers), width))
    values = np.asarray(values, np.float64)
    if values.shape[1] != width:
        raise InputError(f"AMC bone {name!r} has {values.shape[1]} values per frame, the ASF declares {width}")
    return values


def amc_basis(rig, motion: AmcMotion):
    """Blender pose basis matrices (F, J, 4, 4) for every AMC frame (radians, metres)."""
    skeleton = rig.skeleton
    frames = len(motion.frame_numbers)
    angle_scale = np.pi / 180.0 if motion.angle_unit == "deg" else 1.0
    basis = np.tile(np.eye(4), (frames, len(skeleton), 1, 1))
    for i, name in enumerate(skeleton.names):
        bone_channels = rig.channels[i]
        dof = rig.asf.root.order if i == 0 else rig.asf.bones[[b.name for b in rig.asf.bones].index(name)].dof
        values = _motion_values(rig, motion, name, len(dof))
        angles = values.copy()
        angles[:, bone_channels.rotation_columns] *= angle_scale
        motion_rotation = _dof_rotation(angles, bone_channels)
        frame = bone_channels.axis_frame
        rest_rotation = skeleton.rest[i, :3, :3]
        change = rest_rotation.T @ frame
        basis[:, i, :3, :3] = change @ motion_rotation @ change.transpose()
        if bone_channels.translation_columns:
            offset = np.zeros((frames, 3))
            for column, axis in bone_channels.translation_columns:
                offset[:, axis] = values[:, column] * rig.metres_per_unit
            # root translations are global; other bones translate in their axis frame
            global_offset = offset if i == 0 else offset @ frame.T
            basis[:, i, :3, 3] = global_offset @ rest_rotation
    return basis


def basis_to_amc(rig, basis, frame_numbers=None, angle_unit="deg"):
    """An AMC motion (values in `angle_unit` and file lengths) from pose basis (F, J, 4, 4)."""
    skeleton = rig.skeleton
    frames = len(basis)
    angle_scale = 180.0 / np.pi if angle_unit == "deg" else 1.0
    channels = {}
    dofs = {bone.name: bone.dof for bone in rig.asf.bones}
    dofs[ROOT] = rig.asf.root.order
    for i, name in enumerate(skeleton.names):
        dof = dofs[name]
        if not dof:
            continue
        bone_channels = rig.channels[i]
        change = skeleton.rest[i, :3, :3].T @ bone_channels.axis_frame
        motion_rotation = change.T @ basis[:, i, :3, :3] @ change
        values = np.zeros((frames, len(dof)))
        rotation_tokens = "".join(AXES[a] for a in bone_channels.rotation_dof)
        if rotation_tokens:
            order = rotation_tokens + "".join(a for a in AXES if a not in rotation_tokens)
            angles = matrix_to_euler(motion_rotation, order)
            for axis, column in zip(bone_channels.rotation_dof, bone_channels.rotation_columns):
                values[:, column] = angles[:, axis] * angle_scale
        if bone_channels.translation_columns:
            rest_rotation = skeleton.rest[i, :3, :3]
            global_offset = basis[:, i, :3, 3] @ rest_rotation.T
            offset = global_offset if i == 0 else global_offset @ bone_channels.axis_frame
            for column, axis in bone_channels.translation_columns:
                values[:, column] = offset[:, axis] / rig.metres_per_unit
        channels[name] = values
    numbers = np.arange(1, frames + 1) if frame_numbers is None else np.asarray(frame_numbers)
    return AmcMotion(frame_numbers=numbers, channels=channels, angle_unit=angle_unit, fully_specified=True, comments=[])


def acclaim_positions(asf, motion, metres_per_unit):
    """Bone end points (F, B, 3) in metres by the plain Acclaim formula, in asf.bones order.

    An independent route from the file to joint positions, used to check the Blender mapping.
    """
    angle = np.pi / 180.0 if motion.angle_unit == "deg" else 1.0
    frames = len(motion.frame_numbers)
    bones = {bone.name: bone for bone in asf.bones}

    def rotation_of(values, dof, axis_frame):
        total = np.broadcast_to(np.eye(3), (frames, 3, 3)).copy()
        for column, token in enumerate(dof):
            if token in ("rx", "ry", "rz"):
                axis = AXES.index(token[1].upper())
                angles = np.zeros((frames, 3))
                angles[:, axis] = values[:, column] * angle
                total = euler_to_matrix(angles, AXES[axis]) @ total
        return axis_frame @ total @ axis_frame.T

    root_values = motion.channels.get(ROOT, np.zeros((frames, len(asf.root.order))))
    root_frame = euler_to_matrix(asf.root.orientation, asf.root.axis)
    translation = np.zeros((frames, 3))
    for column, token in enumerate(asf.root.order):
        if token in ("tx", "ty", "tz"):
            translation[:, AXES.index(token[1].upper())] = root_values[:, column]
    start = {ROOT: (asf.root.position + translation) * metres_per_unit}
    rotation = {ROOT: rotation_of(root_values, asf.root.order, root_frame)}
    ends = {}
    queue = [ROOT]
    for name in queue:
        for child in asf.hierarchy.get(name, []):
            bone = bones[child]
            values = motion.channels.get(child, np.zeros((frames, len(bone.dof))))
            axis_frame = euler_to_matrix(bone.axis, bone.axis_order)
            rotation[child] = rotation[name] @ rotation_of(np.asarray(values, float), bone.dof, axis_frame)
            direction = np.asarray(bone.direction, float) / np.linalg.norm(bone.direction)
            origin = start[name] if name == ROOT else ends[name]
            ends[child] = origin + (rotation[child] @ (direction * bone.length * metres_per_unit))
            queue.append(child)
    return np.stack([ends[bone.name] for bone in asf.bones], axis=1)
