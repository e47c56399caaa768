"""Everything a fit or track run reads from the scene, gathered and checked before anything changes.

A Capture holds the reference model (as the tracker's TrackerModel), the subject frame, and
lookups for each frame's subject mask (the segmentation cache) and projection (the scene camera),
so the operators and the headless commands see one set of clear errors: no clip, no masks, no
camera, no Subject Plane, no reference model. A frame whose mask is missing from the cache (the
cache deleted or not copied along) is rebuilt by re-segmenting from the cache's key masks.
"""

from dataclasses import dataclass

import numpy as np

from ..core.errors import InputError
from ..core.segment_cache import MaskCache
from ..core.segment_run import SegmentRun
from ..core.tracker_model import build_tracker_model
from . import camera_bridge, rig_bridge, segment_overlay
from .segment import cache_folder, segment_settings
from .segment_bridge import clip_index, clip_source


def reference_armature(context):
    """The active armature when it is a reference model, else the scene's only one."""
    active = context.active_object
    if active is not None and active.type == "ARMATURE" and active.contour_mocap_rig.is_reference:
        return active
    found = [o for o in context.scene.objects if o.type == "ARMATURE" and o.contour_mocap_rig.is_reference]
    if len(found) == 1:
        return found[0]
    if not found:
        raise InputError("there is no reference model: select an armature and run Make Reference Model "
                         "(or Add Default Dog)")
    raise InputError("several reference models are in the scene: make the one to track active")


@dataclass
class Capture:
    scene: object
    clip: object
    armature: object
    model: object            # core TrackerModel
    subject_frame: np.ndarray
    _cache: MaskCache
    _names: list
    _projections: dict
    _rebuilt: bool = False

    def mask(self, frame):
        index = clip_index(self.clip, frame)
        if not 0 <= index < len(self._names):
            raise InputError(f"frame {frame} is outside clip {self.clip.name!r}")
        name = self._names[index]
        if not self._cache.has(name):
            self._rebuild(frame, index)
        width, height = self.clip.size
        return self._cache.read(name, (height, width))

    def _rebuild(self, frame, index):
        """Re-segment the missing masks from the key masks (start frame, corrections) in the cache."""
        width, height = self.clip.size
        keys = {self._names.index(k): k for k in self._cache.key_names() if k in self._names}
        first = min((i for i in keys if i <= index), default=None)
        if first is None or self._rebuilt:
            gone = "" if keys else " (the cache has no key masks to rebuild it from)"
            raise InputError(f"frame {frame} has no subject mask{gone}: run Segment Subject over it")
        self._rebuilt = True
        settings = self.clip.contour_mocap_segment
        end = len(self._names) - 1 if settings.frame_end <= 0 else clip_index(self.clip, settings.frame_end)
        run = SegmentRun(clip_source(self.clip), self._cache,
                         {i: self._cache.read(k, (height, width), keys=True) for i, k in keys.items()},
                         first, max(end, index), segment_settings(settings))
        while run.step():
            pass
        run.finish()
        segment_overlay.forget(self._cache.folder)
        if not self._cache.has(self._names[index]):
            raise InputError(f"frame {frame} has no subject mask: run Segment Subject over it")

    def projection(self, frame):
        if frame not in self._projections:
            self.prefetch([frame])
        return self._projections[frame]

    def prefetch(self, frames):
        """Evaluate the camera on many frames at once (each frame change evaluates the scene)."""
        missing = [f for f in frames if f not in self._projections]
        if missing:
            cameras = camera_bridge.cameras_for_frames(self.scene, self.scene.camera, missing)
            self._projections.update({f: c.projection for f, c in zip(missing, cameras)})


def gather(context):
    """The Capture of the current scene; raises InputError naming what is missing."""
    scene = context.scene
    clip = scene.active_clip
    if clip is None:
        raise InputError("the scene has no active movie clip: open the footage in the Clip Editor")
    if scene.camera is None:
        raise InputError("the scene has no camera: run Set Up Capture Scene or Set Fixed Camera")
    render = camera_bridge.render_size(scene)
    if tuple(render) != tuple(clip.size):
        raise InputError(f"the render size {render[0]}x{render[1]} differs from the clip's "
                         f"{clip.size[0]}x{clip.size[1]}: run Set Up Capture Scene")
    subject = camera_bridge.subject_frame(scene).matrix
    armature = reference_armature(context)
    reference = rig_bridge.reference_from_armature(armature)
    model = build_tracker_model(reference.skeleton, reference.vertices, reference.skin, reference.triangles,
                                armature_matrix=np.array(armature.matrix_world), components=reference.components)
    settings = clip.contour_mocap_segment
    cache = MaskCache(cache_folder(clip, settings))
    names = clip_source(clip).names
    return Capture(scene, clip, armature, model, subject, cache, names, {})
