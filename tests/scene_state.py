"""A snapshot of everything in bpy.data that an operator could change, to compare before/after.

Every bpy.data collection by names and count; objects with their matrix_world, pose bones'
matrix_basis, custom properties and the extension's settings; actions with every key (frame,
value, handles, interpolation); clips with their tracks, markers, solve and settings; scenes
with frame, range, camera, clip, markers and settings; masks with their points; armatures with
their bones' settings. Floats are kept exactly (bit for bit): `diff` reports the first paths
that differ.
"""

import bpy

EXTENSION_SETTINGS = {"objects": ["contour_mocap_rig"], "movieclips": ["contour_mocap_segment"],
                      "scenes": ["contour_mocap_camera"]}


def _value(value):
    if isinstance(value, bpy.types.ID):
        return ("ID", value.name)
    if hasattr(value, "to_dict"):
        return value.to_dict()
    if hasattr(value, "to_list"):
        return value.to_list()
    if hasattr(value, "__len__") and not isinstance(value, str):
        try:
            return tuple(_value(v) for v in value)
        except TypeError:
            pass
    return value


def rna_dump(struct, depth=2):
    """A registered property group's values (nested groups to `depth`)."""
    if struct is None:
        return None
    out = {}
    for prop in struct.bl_rna.properties:
        key = prop.identifier
        if key == "rna_type":
            continue
        value = getattr(struct, key)
        if prop.type == "POINTER":
            out[key] = ("ID", value.name) if isinstance(value, bpy.types.ID) else (
                rna_dump(value, depth - 1) if depth > 0 else None)
        elif prop.type == "COLLECTION":
            out[key] = [rna_dump(item, depth - 1) for item in value] if depth > 0 else len(value)
        else:
            out[key] = _value(value)
    return out


def custom_properties(owner):
    return {key: _value(owner[key]) for key in owner.keys()}


def _matrix(matrix):
    return tuple(tuple(row) for row in matrix)


def _object(obj, settings=True):
    state = {"type": obj.type, "matrix_world": _matrix(obj.matrix_world), "parent": obj.parent and obj.parent.name,
             "custom": custom_properties(obj), "modifiers": [(m.name, m.type) for m in obj.modifiers],
             "vertex_groups": [g.name for g in obj.vertex_groups],
             "action": obj.animation_data.action.name if obj.animation_data and obj.animation_data.action else None}
    if obj.pose is not None:
        state["pose"] = {b.name: (_matrix(b.matrix_basis), b.rotation_mode, custom_properties(b)) for b in obj.pose.bones}
    if settings:
        for name in EXTENSION_SETTINGS["objects"]:
            state[name] = rna_dump(getattr(obj, name, None))
    return state


def _fcurves(action):
    curves = {}
    for layer in action.layers:
        for strip in layer.strips:
            for bag in strip.channelbags:
                for curve in bag.fcurves:
                    curves[(bag.slot.identifier, curve.data_path, curve.array_index)] = [
                        (tuple(k.co), tuple(k.handle_left), tuple(k.handle_right), k.interpolation)
                        for k in curve.keyframe_points]
    return curves


def _clip(clip, settings=True):
    tracking = clip.tracking
    state = {"filepath": clip.filepath, "frame_start": clip.frame_start, "frame_offset": clip.frame_offset,
             "custom": custom_properties(clip), "solved": tracking.reconstruction.is_valid,
             "tracks": {t.name: (t.select, [(m.frame, tuple(m.co), m.mute) for m in t.markers]) for t in tracking.tracks},
             "camera": (tracking.camera.focal_length, tracking.camera.sensor_width, tuple(tracking.camera.principal_point),
                        tracking.camera.k1, tracking.camera.k2, tracking.camera.k3),
             "reconstruction": [(c.frame, _matrix(c.matrix)) for c in tracking.reconstruction.cameras]}
    if settings:
        for name in EXTENSION_SETTINGS["movieclips"]:
            state[name] = rna_dump(getattr(clip, name, None))
    return state


def _scene(scene, settings=True):
    state = {"frame": (scene.frame_current, scene.frame_start, scene.frame_end),
             "camera": scene.camera and scene.camera.name, "clip": scene.active_clip and scene.active_clip.name,
             "render": (scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage),
             "markers": sorted((m.frame, m.name) for m in scene.timeline_markers), "custom": custom_properties(scene),
             "objects": sorted(o.name for o in scene.objects)}
    if settings:
        for name in EXTENSION_SETTINGS["scenes"]:
            state[name] = rna_dump(getattr(scene, name, None))
    return state


def _mask(mask):
    return [[[tuple(p.co) + tuple(p.handle_left) + tuple(p.handle_right) for p in spline.points]
             for spline in layer.splines] for layer in mask.layers]


def _armature(data, settings=True):
    bones = {}
    for bone in data.bones:
        bones[bone.name] = (_matrix(bone.matrix_local), bone.use_deform, custom_properties(bone),
                            rna_dump(getattr(bone, "contour_mocap", None)) if settings else None)
    return {"bones": bones, "custom": custom_properties(data)}


def snapshot(settings=True):
    """The state of bpy.data; `settings=False` leaves out the extension's registered settings
    (which cannot be read while it is unregistered)."""
    state = {}
    for attr in dir(bpy.data):
        collection = getattr(bpy.data, attr, None)
        if isinstance(collection, bpy.types.bpy_prop_collection) and attr not in ("window_managers", "screens",
                                                                                  "workspaces", "brushes"):
            state[attr] = sorted(item.name for item in collection)
    state["objects_detail"] = {o.name: _object(o, settings) for o in bpy.data.objects}
    state["actions_detail"] = {a.name: (_fcurves(a), custom_properties(a)) for a in bpy.data.actions}
    state["clips_detail"] = {c.name: _clip(c, settings) for c in bpy.data.movieclips}
    state["scenes_detail"] = {s.name: _scene(s, settings) for s in bpy.data.scenes}
    state["masks_detail"] = {m.name: _mask(m) for m in bpy.data.masks}
    state["armatures_detail"] = {a.name: _armature(a, settings) for a in bpy.data.armatures}
    state["meshes_detail"] = {m.name: (len(m.vertices), len(m.polygons)) for m in bpy.data.meshes}
    return state


def diff(before, after, path="", limit=8):
    """Paths where two snapshots differ (at most `limit`)."""
    out = []
    if type(before) is not type(after):
        return [f"{path}: {before!r:.80} -> {after!r:.80}"]
    if isinstance(before, dict):
        for key in sorted(set(before) | set(after), key=repr):
            if key not in before or key not in after:
                out.append(f"{path}/{key}: {'added' if key in after else 'removed'}")
            else:
                out += diff(before[key], after[key], f"{path}/{key}", limit)
            if len(out) >= limit:
                break
    elif isinstance(before, (list, tuple)):
        if len(before) != len(after):
            return [f"{path}: {len(before)} items -> {len(after)}"]
        for i, (a, b) in enumerate(zip(before, after)):
            out += diff(a, b, f"{path}[{i}]", limit)
            if len(out) >= limit:
                break
    elif before != before and after != after:  # both NaN
        pass
    elif before != after:
        out.append(f"{path}: {before!r:.80} -> {after!r:.80}")
    return out[:limit]
