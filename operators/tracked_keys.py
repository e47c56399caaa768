"""Pose keys the tracker wrote, told apart from keys the artist set, and written in bulk.

Every key the tracker writes is recorded on the action (per F-curve: frames and the exact values
Blender stored). A key is the tracker's only while its frame and value still match that record;
a key the artist inserted, moved or edited (in Pose Mode, the Dope Sheet or the Graph Editor)
does not match and so counts as the artist's, and no operator overwrites it. The record is plain
ID-property data, so it survives a .blend opened without the extension.
"""

import numpy as np

from . import keys

RECORD = "contour_mocap_tracked"
FIT_SCORE = "contour_mocap_fit"       # keyed custom property: the silhouette IoU of each tracked frame
ACTION_NAME = "Contour Mocap"


def _action(armature):
    animation = armature.animation_data
    return animation.action if animation is not None else None


def _channelbag(armature):
    from bpy_extras import anim_utils

    animation = armature.animation_data
    if animation is None or animation.action is None or animation.action_slot is None:
        return None
    return anim_utils.action_get_channelbag_for_slot(animation.action, animation.action_slot)


def _curve_keys(curve):
    points = np.empty(len(curve.keyframe_points) * 2)
    curve.keyframe_points.foreach_get("co", points)
    return points.reshape(-1, 2)


def artist_frames(armature):
    """Frames holding any pose key that is not the tracker's unchanged key."""
    channelbag = _channelbag(armature)
    if channelbag is None:
        return set()
    record = _action(armature).get(RECORD, {})
    frames = set()
    for curve in channelbag.fcurves:
        if not curve.data_path.startswith("pose.bones"):
            continue
        keyed = _curve_keys(curve)
        stored = record.get(f"{curve.data_path}#{curve.array_index}")
        if stored is None:
            frames.update(int(round(f)) for f in keyed[:, 0])
            continue
        stored = np.asarray(stored, np.float64).reshape(2, -1)
        mine = set(zip(stored[0].tolist(), stored[1].tolist()))
        frames.update(int(round(f)) for f, v in keyed if (float(f), float(v)) not in mine)
    return frames


def keyed_frames(armature):
    channelbag = _channelbag(armature)
    if channelbag is None:
        return set()
    return {int(round(f)) for curve in channelbag.fcurves if curve.data_path.startswith("pose.bones")
            for f in _curve_keys(curve)[:, 0]}


def fit_scores(armature, frames):
    """The keyed fit score of each frame (NaN where none)."""
    channelbag = _channelbag(armature)
    curve = channelbag.fcurves.find(f'["{FIT_SCORE}"]') if channelbag is not None else None
    if curve is None:
        return [float("nan")] * len(frames)
    keys = dict(map(tuple, _curve_keys(curve)))
    return [keys.get(float(f), float("nan")) for f in frames]


def write_tracked(armature, skeleton, frames, basis, scores, moving):
    """Key `frames` (skipping none: the caller leaves artist frames out) and record the keys.

    moving: (J,) bool, the bones whose pose the run changed; others are not keyed.
    """
    channelbag = keys.ensure_channelbag(armature, ACTION_NAME)
    action = _action(armature)
    record = dict(action.get(RECORD, {}))
    frames = np.asarray(frames, np.float64)
    for bone, path, values in keys.pose_channels(armature, skeleton, basis):
        if not moving[bone]:
            continue
        group = skeleton.names[bone]
        for axis in range(values.shape[1]):
            curve = keys.set_curve(channelbag, path, axis, group, frames, values[:, axis])
            written = _curve_keys(curve)
            at_frames = written[np.isin(written[:, 0], frames)]
            key = f"{path}#{axis}"
            previous = np.asarray(record.get(key, np.zeros(0)), np.float64).reshape(2, -1)
            keep = ~np.isin(previous[0], frames)
            merged = np.hstack([previous[:, keep], at_frames.T])
            record[key] = merged.ravel().tolist()
    action[RECORD] = record
    if FIT_SCORE not in armature:
        armature[FIT_SCORE] = 1.0
    keys.set_curve(channelbag, f'["{FIT_SCORE}"]', 0, "Contour Mocap", frames, scores)


def key_pose(armature, skeleton, frame, basis):
    """Key one pose as the artist's (rotation, location and scale of every bone; not recorded)."""
    channelbag = keys.write_pose_keys(armature, skeleton, [frame], basis[None], ACTION_NAME)
    for j, name in enumerate(skeleton.names):
        scale = np.linalg.norm(basis[j, :3, :3], axis=0)
        for axis in range(3):
            keys.set_curve(channelbag, f'pose.bones["{name}"].scale', axis, name, [frame], [scale[axis]])
