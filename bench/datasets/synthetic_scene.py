"""The synthetic footage every rendered dataset shares: a textured ground, a camera that arcs
and dollies around the animal side-on, Workbench renders of the footage and of ground-truth
masks (a second, flat render: subject white, all else black), and the ground truth read from
the posed armature (world joints, their projections through the real Blender camera, in-plane
bone angles about the subject frame's z).

Workbench, not EEVEE: ~0.5 s a frame headless (../shared/notes/blender.md).
"""

import math
from pathlib import Path

import bpy
import cv2
from mathutils import Matrix
import numpy as np

from contour_mocap.core.camera import FrameCamera, intrinsics_from_blender
from contour_mocap.core.metrics import in_plane_angles
from contour_mocap.core.subject_frame import SubjectFrame

from .contract import intrinsics_to_json, matrix_to_json, points_to_json

LENS_MM, SENSOR_MM = 35.0, 36.0
SUBJECT_SHARE = 0.5        # the joints span at most this share of the image width / height
ARC_DEGREES = 30.0         # the camera's azimuth sweeps this much over the clip
ELEVATION_DEGREES = 8.0
DOLLY = 0.12               # relative change of the camera distance over the clip
MIN_PLANE_SHARE = 0.5      # a bone's in-plane angle is undefined below this projected share


# --- ground -------------------------------------------------------------------------------------

def periodic_noise(rng, cells, size):
    """(size, size) smooth noise in 0..1 that wraps around at the edges (tiles without seams)."""
    small = rng.random((cells, cells)).astype(np.float32)
    pad = 2
    wrapped = np.pad(small, pad, mode="wrap")
    step = size / cells
    big = cv2.resize(wrapped, (int(round((cells + 2 * pad) * step)),) * 2, interpolation=cv2.INTER_CUBIC)
    start = int(round(pad * step))
    return big[start:start + size, start:start + size]


def ground_texture(size=1024, seed=0):
    """(size, size, 3) uint8 tileable texture: earthy multi-scale noise with scattered stones,
    so the camera solver finds corners everywhere and the animal stands out from it."""
    rng = np.random.default_rng(seed)
    field = sum(weight * periodic_noise(rng, cells, size) for cells, weight in ((8, 0.5), (32, 0.3), (128, 0.2)))
    base = np.array([70, 110, 140], np.float32)  # BGR of dry soil
    image = base * (0.6 + 0.8 * field[..., None])
    for _ in range(size // 2):
        centre = rng.integers(0, size, 2)
        radius = int(rng.integers(2, max(3, size // 90)))
        factor = float(rng.uniform(0.3, 1.6))
        shade = tuple(float(c) * factor for c in base)
        for dx in (-size, 0, size):          # drawn on every side, so stones cross the seams
            for dy in (-size, 0, size):
                cv2.circle(image, (int(centre[0] + dx), int(centre[1] + dy)), radius, shade, -1)
    return np.clip(image, 0, 255).astype(np.uint8)


def add_ground(scene, texture_path, centre, size):
    """A square ground plane of `size` metres at z = 0 under `centre`, textured with the PNG."""
    half = size / 2.0
    cx, cy = float(centre[0]), float(centre[1])
    verts = [(cx - half, cy - half, 0.0), (cx + half, cy - half, 0.0), (cx + half, cy + half, 0.0),
             (cx - half, cy + half, 0.0)]
    mesh = bpy.data.meshes.new("Ground")
    mesh.from_pydata(verts, [], [(0, 1, 2, 3)])
    uv = mesh.uv_layers.new(name="UVMap")
    repeat = 4.0
    for loop, (u, v) in zip(uv.data, ((0, 0), (repeat, 0), (repeat, repeat), (0, repeat))):
        loop.uv = (u, v)
    material = bpy.data.materials.new("Ground")
    nodes = material.node_tree.nodes
    image_node = nodes.new("ShaderNodeTexImage")
    image_node.image = bpy.data.images.load(str(texture_path))
    material.node_tree.links.new(image_node.outputs["Color"], nodes["Principled BSDF"].inputs["Base Color"])
    nodes.active = image_node
    mesh.materials.append(material)
    ground = bpy.data.objects.new("Ground", mesh)
    scene.collection.objects.link(ground)
    return ground


# --- camera path --------------------------------------------------------------------------------

def look_at(position, target, up=(0.0, 0.0, 1.0)):
    """Blender camera-to-world matrix at `position` looking at `target` (camera -Z forward, +Y up)."""
    forward = np.asarray(target, float) - np.asarray(position, float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    cam_up = np.cross(right, forward)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, cam_up, -forward, position
    return m


def camera_path(frame, targets, length, rise, count, aspect):
    """Camera-to-world per frame: a slow arc about the up axis and a dolly, on the +z side of
    the subject frame (side-on), looking at each frame's target, far enough that the joints'
    `length` spans at most SUBJECT_SHARE of the image width and their `rise` at most
    SUBJECT_SHARE of its height (the mesh reaches past the joints)."""
    tan_half = SENSOR_MM / 2.0 / LENS_MM
    distance = max(length / tan_half, rise / (tan_half / aspect)) / SUBJECT_SHARE / 2.0
    x, up, z = frame.axes[:, 0], frame.axes[:, 1], frame.axes[:, 2]
    elevation = math.radians(ELEVATION_DEGREES)
    matrices = []
    for i in range(count):
        s = i / max(count - 1, 1)
        azimuth = math.radians(ARC_DEGREES) * (s - 0.5)
        d = distance * (1.0 + DOLLY * (0.5 - s))
        direction = math.cos(elevation) * (math.cos(azimuth) * z + math.sin(azimuth) * x) + math.sin(elevation) * up
        matrices.append(look_at(targets[i] + d * direction, targets[i], up))
    return matrices


def smooth_targets(points, sigma=6.0):
    """(F, 3) look-at points: per-frame centres under a Gaussian moving average (a steady
    operator who follows the animal without copying every bob)."""
    p = np.asarray(points, float)
    t = np.arange(len(p), dtype=float)
    weights = np.exp(-0.5 * ((t[:, None] - t[None, :]) / sigma) ** 2)
    return (weights @ p) / weights.sum(axis=1, keepdims=True)


def add_camera(scene, width, height, length):
    """The filming camera; its clip range follows the animal's size (depth precision)."""
    data = bpy.data.cameras.new("Camera")
    data.lens, data.sensor_width, data.sensor_fit = LENS_MM, SENSOR_MM, "HORIZONTAL"
    data.clip_start, data.clip_end = 0.02 * length, 100.0 * length
    camera = bpy.data.objects.new("Camera", data)
    scene.collection.objects.link(camera)
    scene.camera = camera
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    return camera


def blender_intrinsics(scene, camera):
    """core Intrinsics of the real Blender camera at the scene's render size."""
    d, r = camera.data, scene.render
    scale = r.resolution_percentage / 100.0
    return intrinsics_from_blender(lens=d.lens, sensor_width=d.sensor_width, sensor_height=d.sensor_height,
                                   sensor_fit=d.sensor_fit, shift_x=d.shift_x, shift_y=d.shift_y,
                                   width=int(r.resolution_x * scale), height=int(r.resolution_y * scale),
                                   pixel_aspect_x=r.pixel_aspect_x, pixel_aspect_y=r.pixel_aspect_y)


# --- ground truth from the armature -------------------------------------------------------------

def joint_list(armature, deforming, leaf_tails):
    """[(name, bone, 'head'|'tail')]: heads of the deforming bones, plus tails of leaf bones when
    the rig's tails are real joint positions (ASF rigs; glTF importers guess leaf tails)."""
    joints = []
    for bone in armature.data.bones:
        if bone.name not in deforming:
            continue
        joints.append((f"{bone.name}:head", bone.name, "head"))
        if leaf_tails and not bone.children:
            joints.append((f"{bone.name}:tail", bone.name, "tail"))
    return joints


def weighted_bones(meshes):
    """Names of the bones some vertex of the skinned meshes actually follows."""
    names = set()
    for mesh in meshes:
        groups = {g.index: g.name for g in mesh.vertex_groups}
        for vertex in mesh.data.vertices:
            names.update(groups[g.group] for g in vertex.groups if g.weight > 0.0)
    return names


def posed_bone_ends(armature, bones):
    """(B, 3) world heads and (B, 3) world tails of the bones in the current pose."""
    world = np.array(armature.matrix_world)
    heads = np.array([armature.pose.bones[b].head for b in bones], float) @ world[:3, :3].T + world[:3, 3]
    tails = np.array([armature.pose.bones[b].tail for b in bones], float) @ world[:3, :3].T + world[:3, 3]
    return heads, tails


def bone_angles(heads, tails, frame):
    """(F, B) in-plane angle (radians, about the subject frame's z, from its x) of each bone's
    head-to-tail direction (core.metrics.in_plane_angles); NaN where the bone points mostly
    along the plane normal (projection under MIN_PLANE_SHARE of its length)."""
    angles, projected = in_plane_angles(heads, tails, frame.matrix)
    lengths = np.linalg.norm(tails - heads, axis=-1)
    return np.where(projected >= MIN_PLANE_SHARE * lengths, angles, np.nan)


def ground_truth(armature, bones, joints, set_pose, count):
    """Per frame world heads and tails (F, B, 3) of `bones` and joints (F, J, 3)."""
    index = {b: i for i, b in enumerate(bones)}
    heads, tails = [], []
    for i in range(count):
        set_pose(i)
        h, t = posed_bone_ends(armature, bones)
        heads.append(h)
        tails.append(t)
    heads, tails = np.array(heads), np.array(tails)
    picks = [(heads if end == "head" else tails)[:, index[bone]] for _, bone, end in joints]
    return heads, tails, np.stack(picks, axis=1)


def joint_pixels(cameras, world_joints, width, height):
    """(F, J, 2) projections and (F, J) visibility (in front of the camera, inside the image)."""
    pixels, visible = [], []
    for cam, points in zip(cameras, world_joints):
        xy = cam.project(points)
        inside = (cam.depth(points) > 0) & (xy[:, 0] >= 0) & (xy[:, 0] < width) & (xy[:, 1] >= 0) & (xy[:, 1] < height)
        pixels.append(xy)
        visible.append(inside)
    return np.array(pixels), np.array(visible)


def subject_frame_of(joints_world, forward_hint, up=(0.0, 0.0, 1.0)):
    """Subject frame on the ground under the joints' centre: x = `forward_hint` in the ground
    plane, y = world up, z = their cross product (the motion-plane normal)."""
    centre = np.asarray(joints_world, float).reshape(-1, 3).mean(axis=0)
    origin = np.array([centre[0], centre[1], 0.0])
    return SubjectFrame.from_axes(origin, forward_hint, up)


# --- rendering ----------------------------------------------------------------------------------

def prepare_render(scene):
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.render.film_transparent = False
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    if scene.world is None:
        scene.world = bpy.data.worlds.new("World")


def footage_shading(scene):
    shading = scene.display.shading
    shading.light, shading.color_type = "STUDIO", "TEXTURE"
    shading.show_shadows, shading.show_cavity, shading.show_object_outline = False, False, False
    scene.display.render_aa = "8"
    scene.world.color = (0.55, 0.7, 0.9)  # sky


def mask_shading(scene, subjects):
    shading = scene.display.shading
    shading.light, shading.color_type = "FLAT", "OBJECT"
    shading.show_shadows, shading.show_cavity, shading.show_object_outline = False, False, False
    shading.show_specular_highlight = False
    scene.display.render_aa = "OFF"
    scene.world.color = (0.0, 0.0, 0.0)
    for obj in scene.objects:
        obj.color = (1.0, 1.0, 1.0, 1.0) if obj in subjects else (0.0, 0.0, 0.0, 1.0)


def render_pass(scene, camera, matrices, set_pose, folder, stems):
    """Render every frame into folder/<stem>.png with the given camera matrices."""
    folder.mkdir(parents=True, exist_ok=True)
    for i, stem in enumerate(stems):
        set_pose(i)
        camera.matrix_world = Matrix([list(map(float, row)) for row in matrices[i]])
        scene.render.filepath = str(folder / f"{stem}.png")
        bpy.ops.render.render(write_still=True)


def binarize_masks(folder, stems):
    """Rewrite the flat renders as single-channel 0/255 masks."""
    for stem in stems:
        path = folder / f"{stem}.png"
        grey = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        cv2.imwrite(str(path), np.where(grey > 127, 255, 0).astype(np.uint8))


def film(scene, armature, subjects, set_pose, count, out_dir, *, forward_hint, leaf_tails, name,
         reference, fps, width, height, badja_joints=(), seed=0):
    """Render footage and masks of `count` frames and return the dataset.json dict.

    set_pose(i) puts the scene at clip frame i. The ground, camera and world are added here.
    badja_joints [(BADJA name, bone, end)] (the rig's bench/correspondences file) are filmed as
    extra joints under their BADJA names, so another rig can be scored on them.
    """
    out_dir = Path(out_dir)
    stems = [f"{i:05d}" for i in range(count)]
    deforming = weighted_bones(subjects)
    own = joint_list(armature, deforming, leaf_tails)
    joints = own + list(badja_joints)
    bones = [b.name for b in armature.data.bones if b.name in deforming]
    point_bones = list(dict.fromkeys(bones + [bone for _, bone, _ in joints]))

    heads, tails, world_joints = ground_truth(armature, point_bones, joints, set_pose, count)
    world_own = world_joints[:, :len(own)]     # the rig's own joints frame the shot
    frame = subject_frame_of(world_own[0], forward_hint)
    angles = bone_angles(heads[:, :len(bones)], tails[:, :len(bones)], frame)
    local = frame.to_local(world_own.reshape(-1, 3)).reshape(world_own.shape)
    length = float(np.ptp(local[0, :, 0]))
    rise = float(np.ptp(local[:, :, 1]))
    centres = (world_own.min(axis=1) + world_own.max(axis=1)) / 2.0   # box centres
    targets = smooth_targets(centres)
    span = float(np.ptp(centres[:, :2], axis=0).max()) + length

    texture = ground_texture(seed=seed)
    texture_path = out_dir / "ground.png"
    out_dir.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(texture_path), texture)
    add_ground(scene, texture_path, targets.mean(axis=0), size=max(8.0 * length, 3.0 * span))
    camera = add_camera(scene, width, height, length)
    matrices = camera_path(frame, targets, length, rise, count, width / height)
    prepare_render(scene)
    footage_shading(scene)
    render_pass(scene, camera, matrices, set_pose, out_dir / "frames", stems)
    mask_shading(scene, subjects)
    render_pass(scene, camera, matrices, set_pose, out_dir / "masks", stems)
    binarize_masks(out_dir / "masks", stems)

    intrinsics = blender_intrinsics(scene, camera)
    cameras = [FrameCamera(intrinsics, np.array(camera_matrix(m))) for m in matrices]
    pixels, visible = joint_pixels(cameras, world_joints, width, height)
    return {
        "name": name, "width": width, "height": height, "fps": fps, "frames": stems,
        "images": [f"frames/{s}.png" for s in stems], "masks": [f"masks/{s}.png" for s in stems],
        "camera": {"fixed": False, "intrinsics": intrinsics_to_json(intrinsics),
                   "camera_to_world": [matrix_to_json(camera_matrix(m)) for m in matrices]},
        "subject_frame": matrix_to_json(frame.matrix),
        "reference": reference,
        "joints": {"names": [j[0] for j in joints], "bones": [[j[1], j[2]] for j in joints],
                   "sets": {"rig": [j[0] for j in own], "badja": [j[0] for j in badja_joints]},
                   "pixels": [points_to_json(p) for p in pixels], "visible": visible.tolist()},
        "joints_3d": [points_to_json(p) for p in world_joints],
        "angles": {"names": bones, "values": [[None if math.isnan(a) else float(a) for a in row] for row in angles]},
        "initial_frame": 0,
    }


def camera_matrix(matrix):
    """The matrix Blender ends up with (its float32 storage), so ground truth matches the render."""
    return np.array(matrix, dtype=np.float32).astype(float)
