"""Generates the project's own default dog: an ASF skeleton, an OBJ mesh and WGT skin weights.

Everything is made here from numbers in this file (no third-party asset), in the subject frame:
x is the direction of travel (the nose points +x), y is up, z is the normal of the motion plane
(the dog's right side is +z). Lengths are metres; the ASF says `length 0.0254`, which by CMU's
rule (metres = value * 0.0254 / length) makes every file length a length in metres.

The mesh is the zero set of a smooth union of round cones and ellipsoids placed on the joints,
polygonized by surface nets (core/implicit_mesh.py). Skin weights come from each vertex's
distance to the bone segments, scaled by each bone's flesh radius, blended over the nearest
bone and its hierarchy neighbours. The written numbers come from plain arithmetic and square
roots (the axis angles' trigonometry is rounded to 1e-4 degrees) and are rounded on output, so a
re-run writes the same bytes.

    .venv/bin/python tools/make_default_dog.py [--out assets/default_dog] [--render DIR]
"""

import argparse
import math
import sys
from pathlib import Path

import numpy as np

try:   # the venv links the repository as the package (make venv)
    from contour_mocap.core import implicit_mesh as im
    from contour_mocap.core.asf import AsfBone, AsfRoot, AsfSkeleton, format_asf
    from contour_mocap.core.obj_mesh import ObjMesh, format_obj
    from contour_mocap.core.rotations import matrix_to_euler
    from contour_mocap.core.wgt import SkinWeightsFile, format_wgt
except ImportError:
    raise SystemExit("run with the project's venv: .venv/bin/python tools/make_default_dog.py")

REPO = Path(__file__).resolve().parent.parent

NAME = "default_dog"
ROOT_POSITION = (0.0, 0.53, 0.0)   # the lumbosacral joint, above the hips
CELL = 0.021                      # surface-nets grid spacing (m): ~4,000 vertices
WEIGHT_STEPS = 10000               # weights are written as multiples of 1/10000
MAX_INFLUENCES = 4
MIN_WEIGHT = 0.02                  # smaller influences are dropped
SMOOTHING_ROUNDS = 3               # weight smoothing along the skin

# Bones in file order: name, parent, tail position (left side for l* bones: the dog's left is -z),
# flesh radius around the bone (m, for the skin weights), dof with limits in degrees.
# Each bone's ASF axis frame has the bone along one of its signed axes and its z axis as near the
# motion plane's normal as the bone allows (exactly, for every bone but the shoulder blades), so
# rz bends in the motion plane: positive turns the far end from +x towards +y (nose up, paw
# forward). Right-side limits are the left's with rx and ry mirrored.
FREE_SPINE = {"rx": (-15, 15), "ry": (-20, 20), "rz": (-20, 20)}
BONES = [
    # torso: the spine from the pelvis forward
    ("lowerback", "root", (0.20, 0.545, 0.0), 0.14, FREE_SPINE),
    ("upperback", "lowerback", (0.42, 0.555, 0.0), 0.15, FREE_SPINE),
    ("thorax", "upperback", (0.56, 0.55, 0.0), 0.13, FREE_SPINE),
    # neck and head; the head bone runs from the skull's base to the jaw hinge, so the jaw
    # opens about the right point; snout carries the muzzle rigidly (no dof)
    ("lowerneck", "thorax", (0.645, 0.645, 0.0), 0.085, {"rx": (-30, 30), "ry": (-40, 40), "rz": (-65, 40)}),
    ("upperneck", "lowerneck", (0.70, 0.735, 0.0), 0.07, {"rx": (-30, 30), "ry": (-40, 40), "rz": (-65, 40)}),
    ("head", "upperneck", (0.765, 0.70, 0.0), 0.065, {"rx": (-35, 35), "ry": (-40, 40), "rz": (-50, 50)}),
    ("snout", "head", (0.915, 0.705, 0.0), 0.04, {}),
    ("jaw", "head", (0.885, 0.667, 0.0), 0.03, {"rz": (-35, 0)}),
    # hind quarters: pelvis (locked) to the hip joints, then the hind legs
    ("pelvis", "root", (-0.06, 0.46, 0.0), 0.09, {}),
    ("lhipjoint", "pelvis", (-0.06, 0.46, -0.07), 0.05, {}),
    ("lfemur", "lhipjoint", (0.03, 0.30, -0.07), 0.075, {"rx": (-30, 20), "ry": (-30, 30), "rz": (-50, 70)}),
    ("ltibia", "lfemur", (-0.06, 0.15, -0.07), 0.04, {"rz": (-90, 40)}),
    ("lhindpaw", "ltibia", (-0.05, 0.045, -0.07), 0.027, {"rx": (-10, 10), "ry": (-10, 10), "rz": (-40, 90)}),
    ("lhindtoes", "lhindpaw", (0.005, 0.022, -0.07), 0.026, {"rx": (-10, 10), "ry": (-10, 10), "rz": (-60, 45)}),
    # tail: sacrum (locked) to the tail's root, then five segments tapering
    ("sacrum", "root", (-0.11, 0.525, 0.0), 0.10, {}),
    ("tail1", "sacrum", (-0.19, 0.50, 0.0), 0.04, {"rx": (-20, 20), "ry": (-50, 50), "rz": (-60, 70)}),
    ("tail2", "tail1", (-0.26, 0.455, 0.0), 0.035, {"rx": (-20, 20), "ry": (-45, 45), "rz": (-45, 45)}),
    ("tail3", "tail2", (-0.32, 0.40, 0.0), 0.03, {"rx": (-20, 20), "ry": (-45, 45), "rz": (-45, 45)}),
    ("tail4", "tail3", (-0.36, 0.33, 0.0), 0.026, {"rx": (-20, 20), "ry": (-45, 45), "rz": (-45, 45)}),
    ("tail5", "tail4", (-0.385, 0.255, 0.0), 0.022, {"rx": (-20, 20), "ry": (-45, 45), "rz": (-45, 45)}),
    # fore legs: the shoulder blade hangs from the withers, forward and out to the shoulder joint
    ("lscapula", "upperback", (0.58, 0.41, -0.075), 0.06, {"rx": (-10, 10), "ry": (-15, 15), "rz": (-35, 35)}),
    ("lhumerus", "lscapula", (0.50, 0.28, -0.075), 0.05, {"rx": (-20, 20), "ry": (-30, 30), "rz": (-60, 60)}),
    ("lradius", "lhumerus", (0.505, 0.075, -0.075), 0.034, {"rz": (-130, 10)}),
    ("lforepaw", "lradius", (0.525, 0.035, -0.075), 0.027, {"rx": (-10, 10), "ry": (-10, 10), "rz": (-100, 30)}),
    ("lforetoes", "lforepaw", (0.578, 0.022, -0.075), 0.026, {"rx": (-10, 10), "ry": (-10, 10), "rz": (-60, 45)}),
]


_SIDED = {name[1:] for name, *_ in BONES if name.startswith("l") and name not in ("lowerback", "lowerneck")}


def other_side(name):
    """The mirror partner's name (lfemur <-> rfemur); unpaired bones are their own."""
    if name[:1] in ("l", "r") and name[1:] in _SIDED:
        return {"l": "r", "r": "l"}[name[0]] + name[1:]
    return name


def all_bones():
    """The bone table with the right side added after each left-side chain."""
    bones = []
    for name, parent, tail, radius, dof in BONES:
        bones.append((name, parent, np.array(tail), radius, dof))
    for name, parent, tail, radius, dof in BONES:
        if other_side(name) != name:
            # mirroring z flips rotations about the frame's x and y, not about z
            flipped = {axis: ((-hi, -lo) if axis in ("rx", "ry") else (lo, hi))
                       for axis, (lo, hi) in dof.items()}
            bones.append((other_side(name), other_side(parent), np.array(tail) * (1, 1, -1), radius, flipped))
    return bones


def joint_table():
    """name -> (head, tail, flesh radius, dof, parent), metres, in file order."""
    table = {}
    ends = {"root": np.array(ROOT_POSITION)}
    for name, parent, tail, radius, dof in all_bones():
        table[name] = (ends[parent], tail, radius, dof, parent)
        ends[name] = tail
    return table


# --------------------------------------------------------------------------- skeleton

def radians_printing_as(degrees):
    """The float of radians that the ASF writer (value * 180/pi, shortest repr) prints closest to
    `degrees`: exactly `degrees` where some float allows it (15 and 30 have none; they print as
    15.000000000000002)."""
    value = degrees * math.pi / 180.0
    candidates = [value]
    for direction in (math.inf, -math.inf):
        candidate = value
        for _ in range(64):
            candidate = float(np.nextafter(candidate, direction))
            candidates.append(candidate)
    return min(candidates, key=lambda c: (abs(c * (180.0 / math.pi) - degrees),
                                          len(repr(c * (180.0 / math.pi)))))


def axis_frame_angles(direction):
    """ASF `axis` angles (degrees, XYZ) of a frame with the bone along one signed local axis.

    Bones in the motion plane get a rotation about z alone, with the bone along whichever of
    +-x, +-y is nearest; a bone leaning out of the plane (the shoulder blades) keeps its local z
    as close to the plane normal as it can. Angles are rounded to 1e-4 degrees.
    """
    x, y, z = direction
    if abs(z) > 0.9:                        # a sideways offset (hip joints): the frame is global
        return (0.0, 0.0, 0.0)
    heading = math.degrees(math.atan2(y, x))
    nearest = round(heading / 90.0) * 90.0  # the local axis the bone runs along
    if abs(z) < 1e-12:
        angle = (heading - nearest + 180.0) % 360.0 - 180.0
        return (0.0, 0.0, round(angle, 4) + 0.0)
    along = -direction if nearest in (-90.0, 180.0, -180.0) else direction
    normal = np.array([0.0, 0.0, 1.0]) - z * direction
    normal /= np.sqrt(normal @ normal)
    if nearest in (90.0, -90.0):            # the bone along +-y: frame columns x, y, z
        frame = np.column_stack([np.cross(along, normal), along, normal])
    else:                                   # the bone along +-x
        frame = np.column_stack([along, np.cross(normal, along), normal])
    return tuple(round(float(math.degrees(a)), 4) + 0.0 for a in matrix_to_euler(frame, "XYZ"))


def build_skeleton():
    bones = []
    for index, (name, (head, tail, _, dof, _)) in enumerate(joint_table().items(), start=1):
        offset = tail - head
        length = float(np.sqrt(offset @ offset))
        direction = np.array([round(float(c), 6) + 0.0 for c in offset / length])
        angles = axis_frame_angles(offset / length)
        channels = tuple(axis for axis in ("rx", "ry", "rz") if axis in dof)
        bones.append(AsfBone(
            name=name, id=index, direction=direction, length=round(length, 4),
            axis=np.array([radians_printing_as(a) for a in angles]), axis_order="XYZ",
            dof=channels,
            limits=[tuple(radians_printing_as(v) for v in dof[axis]) for axis in channels]))
    hierarchy = {}
    for name, (_, _, _, _, parent) in joint_table().items():
        hierarchy.setdefault(parent, []).append(name)
    documentation = "\n".join([
        "Contour Mocap's default dog, generated by tools/make_default_dog.py (do not edit by hand).",
        "Frame: x forward (nose +x), y up, z the dog's right; the rest pose stands on y = 0.",
        "Lengths are metres: length 0.0254 with CMU's rule metres = value * 0.0254 / length.",
        "pelvis and sacrum are locked (no dof); l*/r* bones are left/right pairs.",
    ])
    return AsfSkeleton(
        name=NAME, version="1.10", units={"mass": 1.0, "length": 0.0254, "angle": "deg"},
        documentation=documentation,
        root=AsfRoot(order=("tx", "ty", "tz", "rx", "ry", "rz"), axis="XYZ",
                     position=np.array(ROOT_POSITION), orientation=np.zeros(3)),
        bones=bones, hierarchy=hierarchy)


# --------------------------------------------------------------------------- mesh

def body_parts():
    """(kind, parameters, fillet width) of each shape of the midline and the left side, in the
    order they are merged; the right side is the mirror image (see dog_distance)."""
    joints = joint_table()

    def tail_of(name):
        return joints[name][1]

    j = {n: tail_of("l" + n) for n in ("hipjoint", "femur", "tibia", "hindpaw", "scapula",
                                       "humerus", "radius", "forepaw")}
    parts = [
        # torso: ribcage, belly tucking up to the flank, rump, and the top line along the spine
        ("ellipsoid", ((0.40, 0.445, 0.0), (0.205, 0.155, 0.122)), 0.0),
        ("cone", ((0.24, 0.455, 0.0), (0.02, 0.475, 0.0), 0.12, 0.098), 0.07),
        ("ellipsoid", ((-0.035, 0.47, 0.0), (0.115, 0.1, 0.1)), 0.06),
        ("cone", (ROOT_POSITION, tail_of("upperback"), 0.05, 0.045), 0.05),
        # neck
        ("cone", ((0.50, 0.50, 0.0), tail_of("lowerneck"), 0.1, 0.072), 0.07),
        ("cone", (tail_of("lowerneck"), tail_of("upperneck"), 0.072, 0.06), 0.04),
        # head: skull, muzzle, nose, lower jaw
        ("ellipsoid", ((0.748, 0.742, 0.0), (0.072, 0.06, 0.057)), 0.04),
        ("cone", ((0.79, 0.717, 0.0), (0.895, 0.703, 0.0), 0.043, 0.028), 0.035),
        ("ellipsoid", ((0.903, 0.703, 0.0), (0.022, 0.02, 0.021)), 0.012),
        ("cone", ((0.77, 0.69, 0.0), (0.875, 0.675, 0.0), 0.032, 0.019), 0.03),
        # pricked ears, leaning out and back
        ("cone", ((0.728, 0.785, -0.033), (0.708, 0.868, -0.052), 0.028, 0.011), 0.025),
        # hind leg: thigh, second thigh, hock to paw, paw
        ("cone", (j["hipjoint"] + (0.005, 0.01, 0.0), j["femur"], 0.072, 0.045), 0.06),
        ("cone", (j["femur"], j["tibia"], 0.043, 0.026), 0.035),
        ("cone", (j["tibia"], j["hindpaw"], 0.026, 0.022), 0.02),
        ("ellipsoid", ((-0.025, 0.026, -0.07), (0.042, 0.026, 0.03)), 0.025),
        # fore leg: shoulder, upper arm, forearm, pastern, paw
        ("cone", ((0.45, 0.53, -0.045), j["scapula"], 0.048, 0.047), 0.05),
        ("cone", (j["scapula"], j["humerus"], 0.045, 0.038), 0.04),
        ("cone", (j["humerus"], j["radius"], 0.036, 0.025), 0.03),
        ("cone", (j["radius"], j["forepaw"], 0.025, 0.022), 0.02),
        ("ellipsoid", ((0.552, 0.026, -0.075), (0.042, 0.026, 0.03)), 0.025),
    ]
    radii = (0.036, 0.032, 0.029, 0.026, 0.023, 0.02)
    parts.append(("cone", (tail_of("sacrum"), tail_of("tail1"), radii[0], radii[1]), 0.04))
    for k in range(2, 6):
        # a plain union: segments of equal radius at their joint meet smoothly, a fillet would bulge
        parts.append(("cone", (tail_of(f"tail{k - 1}"), tail_of(f"tail{k}"), radii[k - 1], radii[k]), 0.0))
    return parts


def dog_distance(points):
    """Signed distance to the dog. Points are folded onto the left half (z <= 0) first, which
    mirrors the left limbs exactly; no shape of one side reaches the midline's surface."""
    folded = np.array(points, np.float64)
    folded[:, 2] = -np.abs(folded[:, 2])
    distance = None
    for kind, params, blend in body_parts():
        value = im.ellipsoid(folded, *params) if kind == "ellipsoid" else im.round_cone(folded, *params)
        distance = value if distance is None else im.smooth_min(distance, value, blend)
    return distance


def mirror_partners(vertices):
    """(V,) index of each vertex's mirror image across z = 0 (the mesh is built symmetric, to
    rounding), checked to be a perfect pairing."""
    mirrored = vertices * (1.0, 1.0, -1.0)
    partner = np.empty(len(vertices), np.int64)
    gap = np.empty(len(vertices))
    for start in range(0, len(vertices), 512):
        block = mirrored[start:start + 512]
        distance = ((block[:, None, :] - vertices[None]) ** 2).sum(-1)
        partner[start:start + 512] = np.argmin(distance, axis=1)
        gap[start:start + 512] = distance.min(axis=1)
    if gap.max() > 1e-18 or not (partner[partner] == np.arange(len(vertices))).all():
        raise SystemExit("the dog's mesh is not mirror-symmetric")
    return partner


def build_mesh():
    vertices, triangles = im.mesh_from_distance(dog_distance, (-0.45, -0.01, -0.2), (0.97, 0.9, 0.2), CELL)
    problems = im.closed_surface_problems(triangles, len(vertices))
    if problems:
        raise SystemExit("the dog's mesh is not a closed surface: " + "; ".join(problems))
    # the two halves agree to rounding; make them agree exactly, the left half leading
    partner = mirror_partners(vertices)
    left = vertices[:, 2] < 0
    vertices[partner[left]] = vertices[left] * (1.0, 1.0, -1.0)
    return ObjMesh(vertices, triangles)


# --------------------------------------------------------------------------- skin weights

def segment_distances(points, heads, tails):
    """(V, B) distance of each point to each bone segment."""
    axis = tails - heads                                       # (B, 3)
    relative = points[:, None, :] - heads[None]                # (V, B, 3)
    along = (relative * axis[None]).sum(-1) / (axis * axis).sum(-1)[None]
    along = np.clip(along, 0.0, 1.0)
    offset = relative - along[..., None] * axis[None]
    return np.sqrt((offset * offset).sum(-1))


def hierarchy_neighbours(names, parents):
    """(B, B) bool: a bone, its parent, its children and its siblings may share skin."""
    index = {name: i for i, name in enumerate(names)}
    parent = np.array([index.get(p, -1) for p in parents])
    near = np.eye(len(names), dtype=bool)
    for i, p in enumerate(parent):
        if p >= 0:
            near[i, p] = near[p, i] = True
        near[i] |= parent == p                                # siblings (the root's children too)
    return near


def smooth_over_surface(values, triangles, rounds):
    """Each round moves every vertex's row of `values` halfway to the mean of its neighbours'."""
    edges = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    count = np.bincount(edges[:, 0], minlength=len(values)).astype(np.float64)
    for _ in range(rounds):
        total = np.stack([np.bincount(edges[:, 0], weights=values[edges[:, 1], j], minlength=len(values))
                          for j in range(values.shape[1])], axis=1)
        values = 0.5 * values + 0.5 * total / count[:, None]
    return values


def skin_weights(vertices, triangles):
    """Per vertex up to MAX_INFLUENCES (bone index, weight) pairs as a padded WGT table.

    A vertex's distance to a bone is measured in units of that bone's flesh radius, so belly skin
    follows the spine rather than the nearby thigh. The nearest bone and its hierarchy neighbours
    share the vertex by inverse fourth power of that distance, which blends over joints; a few
    rounds of smoothing along the surface then remove the seams where the nearest bone changes
    (smoothing follows the skin, so it never leaks across the gap between two legs).
    """
    table = joint_table()
    names = list(table)
    heads = np.array([table[n][0] for n in names])
    tails = np.array([table[n][1] for n in names])
    radii = np.array([table[n][2] for n in names])
    near = hierarchy_neighbours(names, [table[n][4] for n in names]).astype(np.float64)
    scaled = segment_distances(vertices, heads, tails) / radii[None]
    inverse = 1.0 / np.maximum(scaled, 1e-6)
    inverse2 = inverse * inverse
    inverse4 = inverse2 * inverse2
    # how much each bone counts as "the nearest": a sharp, continuous version of argmin
    nearest = inverse4 * inverse4
    nearest /= nearest.sum(1, keepdims=True)
    allowed = np.einsum("vc,cb->vb", nearest, near)
    dense = inverse4 * allowed
    dense = smooth_over_surface(dense / dense.sum(1, keepdims=True), triangles, SMOOTHING_ROUNDS)
    # the triangulation is not quite symmetric, so neither is the smoothing: average each vertex
    # with its mirror image (left bones swapped for right) to make the weights mirror exactly
    bone_mirror = [names.index(other_side(name)) for name in names]
    dense = 0.5 * (dense + dense[mirror_partners(vertices)][:, bone_mirror])
    order = np.argsort(-dense, axis=1, kind="stable")[:, :MAX_INFLUENCES]
    chosen = np.take_along_axis(dense, order, axis=1)
    chosen /= chosen.sum(1, keepdims=True)
    chosen = np.where(chosen < MIN_WEIGHT, 0.0, chosen)       # drop influences too small to matter
    chosen /= chosen.sum(1, keepdims=True)
    steps = np.floor(chosen * WEIGHT_STEPS + 0.5).astype(np.int64)
    steps[:, 0] += WEIGHT_STEPS - steps.sum(1)                 # exact sums: the largest absorbs rounding
    return SkinWeightsFile(joints=names, indices=np.where(steps > 0, order, 0),
                           weights=steps / WEIGHT_STEPS,
                           comments=["# Contour Mocap default dog, generated by tools/make_default_dog.py"])


# --------------------------------------------------------------------------- files

def generate():
    """{file name: bytes} of the default dog."""
    skeleton = build_skeleton()
    mesh = build_mesh()
    weights = skin_weights(mesh.vertices, mesh.triangles)
    header = ("Contour Mocap default dog, generated by tools/make_default_dog.py\n"
              "frame: x forward, y up, z the dog's right; metres; rest pose of default_dog.asf")
    return {
        f"{NAME}.asf": format_asf(skeleton).encode(),
        f"{NAME}.obj": format_obj(mesh, header).encode(),
        f"{NAME}.wgt": format_wgt(weights).encode(),
    }


def write(out_dir):
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = generate()
    for name, data in files.items():
        (out_dir / name).write_bytes(data)
    return {name: out_dir / name for name in files}


# A trotting pose for the pictures, in ASF dof degrees (all within the limits).
PICTURE_POSE = {"lfemur": {"rz": 35}, "ltibia": {"rz": -45}, "lhindpaw": {"rz": 40},
                "rfemur": {"rz": -20}, "rhumerus": {"rz": 30}, "rradius": {"rz": -70},
                "rforepaw": {"rz": -60}, "lhumerus": {"rz": -15}, "lowerneck": {"rz": -15},
                "head": {"rz": 20, "ry": 15}, "tail1": {"rz": -40}, "tail2": {"ry": 25}, "tail3": {"ry": 25}}


def posed_mesh(out_dir, pose=PICTURE_POSE):
    """The shipped dog posed by the core's Acclaim kinematics and linear blend skinning."""
    from contour_mocap.core.amc import AmcMotion
    from contour_mocap.core.asf import read_asf
    from contour_mocap.core.asf_rig import amc_basis, asf_rig
    from contour_mocap.core.obj_mesh import read_obj
    from contour_mocap.core.skeleton import forward_kinematics
    from contour_mocap.core.skinning import SkinWeights, linear_blend_skinning, skinning_matrices
    from contour_mocap.core.wgt import read_wgt

    out_dir = Path(out_dir)
    asf, mesh = read_asf(out_dir / f"{NAME}.asf"), read_obj(out_dir / f"{NAME}.obj")
    weights = read_wgt(out_dir / f"{NAME}.wgt")
    rig = asf_rig(asf)
    channels = {name: np.array([[values.get(axis, 0.0) for axis in asf.bone(name).dof]])
                for name, values in pose.items()}
    motion = AmcMotion(frame_numbers=np.array([1]), channels=channels, angle_unit="deg")
    world = forward_kinematics(rig.skeleton, amc_basis(rig, motion)[0])
    index = np.array([rig.skeleton.index(name) for name in weights.joints])
    vertices = linear_blend_skinning(mesh.vertices, SkinWeights(index[weights.indices], weights.weights),
                                     skinning_matrices(rig.skeleton, world))
    return ObjMesh(vertices, mesh.triangles)


def render(asset_dir, out_dir, size=(720, 450)):
    """Workbench pictures: the rest pose from the dog's left side and from three-quarters front,
    and PICTURE_POSE from three-quarters front.

    Blender's OBJ importer turns the file's y-up frame into Blender's z-up one, so the dog's
    left (-z in the file) faces Blender's +y.
    """
    import tempfile

    import bpy
    from mathutils import Vector

    posed = Path(tempfile.mkdtemp()) / "posed.obj"
    posed.write_text(format_obj(posed_mesh(asset_dir)))
    shots = (("side", Path(asset_dir) / f"{NAME}.obj", (0.27, 3.0, 0.42)),
             ("three_quarter", Path(asset_dir) / f"{NAME}.obj", (2.0, 1.9, 1.1)),
             ("posed", posed, (2.0, 1.9, 1.1)))
    paths = []
    for view, obj_path, place in shots:
        bpy.ops.wm.read_factory_settings(use_empty=True)
        bpy.ops.wm.obj_import(filepath=str(obj_path))
        dog = bpy.context.selected_objects[0]
        for polygon in dog.data.polygons:
            polygon.use_smooth = True
        dog.color = (0.78, 0.6, 0.38, 1.0)
        bpy.ops.mesh.primitive_plane_add(size=4.0, location=(0.25, 0.0, 0.0))
        bpy.context.active_object.color = (0.55, 0.6, 0.55, 1.0)
        scene = bpy.context.scene
        scene.render.engine = "BLENDER_WORKBENCH"
        scene.display.shading.light = "STUDIO"
        scene.display.shading.color_type = "OBJECT"
        scene.display.shading.show_shadows = True
        scene.display.shading.show_cavity = True
        scene.render.resolution_x, scene.render.resolution_y = size
        scene.render.image_settings.file_format = "PNG"
        camera = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
        scene.collection.objects.link(camera)
        scene.camera = camera
        camera.data.lens = 50.0
        camera.location = place
        camera.rotation_euler = (Vector((0.27, 0.0, 0.42)) - Vector(place)).to_track_quat("-Z", "Y").to_euler()
        path = Path(out_dir) / f"{NAME}_{view}.png"
        scene.render.filepath = str(path)
        bpy.ops.render.render(write_still=True)
        paths.append(path)
    posed.unlink()
    posed.parent.rmdir()
    return paths


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=str(REPO / "assets" / NAME), help="output folder")
    parser.add_argument("--render", metavar="DIR",
                        help="also render pictures of the rest pose and a trotting pose (PNG) into DIR (needs bpy)")
    args = parser.parse_args(argv)
    paths = write(args.out)
    if args.render:
        paths.update({p.name: p for p in render(args.out, args.render)})
    for path in paths.values():
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
