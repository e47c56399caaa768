"""The cached mask drawn over the footage in the Clip Editor (a draw handler, not an operator).

The Clip Editor's view2d maps 0..1 frame coordinates to region pixels, so the frame's corners
are found with view_to_region and the mask is drawn there as a tinted texture. Nothing is drawn
in background mode (no GPU, no window), and a frame without a cached mask draws nothing.
"""

from pathlib import Path

import bpy
import numpy as np

_handle = None
_texture_cache = {}  # (path, mtime, opacity) -> GPUTexture of the last mask drawn
_names = {}  # (clip file path, source) -> the footage's frame names (listing a folder per redraw is slow)


def forget(folder):
    """Drop textures of a cache folder after a run rewrote it."""
    for key in [k for k in _texture_cache if Path(k[0]).parent == Path(folder)]:
        del _texture_cache[key]
    _names.clear()


def _texture(path, opacity):
    import cv2
    import gpu

    key = (str(path), path.stat().st_mtime, round(opacity, 3))
    texture = _texture_cache.get(key)
    if texture is None:
        mask = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if mask is None:
            return None
        rgba = np.zeros(mask.shape + (4,), np.float32)
        rgba[..., 1] = 1.0
        rgba[..., 3] = (mask[::-1] > 127) * opacity  # GPU rows go bottom-up
        buffer = gpu.types.Buffer('FLOAT', rgba.size, rgba.ravel())  # numpy: copied as one block
        texture = gpu.types.GPUTexture((mask.shape[1], mask.shape[0]), format='RGBA32F', data=buffer)
        _texture_cache.clear()
        _texture_cache[key] = texture
    return texture


def _draw():
    if bpy.app.background:
        return
    context = bpy.context
    space, region, scene = context.space_data, context.region, context.scene
    clip = getattr(space, "clip", None)
    if clip is None or scene is None or not hasattr(clip, "contour_mocap_segment"):
        return
    settings = clip.contour_mocap_segment
    if not settings.show_overlay or not settings.cache_dir:
        return
    from ..core.errors import ContourMocapError
    from .segment_bridge import clip_index, clip_source
    key = (clip.filepath, clip.source)
    if key not in _names:
        try:
            _names[key] = clip_source(clip).names
        except ContourMocapError:  # missing footage: the clip editor shows that itself
            return
    names = _names[key]
    index = clip_index(clip, scene.frame_current)
    if not 0 <= index < len(names):
        return
    path = Path(bpy.path.abspath(settings.cache_dir)) / f"{names[index]}.png"
    if not path.is_file():
        return
    texture = _texture(path, settings.overlay_opacity)
    if texture is None:
        return
    import gpu
    from gpu_extras.batch import batch_for_shader

    x0, y0 = region.view2d.view_to_region(0.0, 0.0, clip=False)
    x1, y1 = region.view2d.view_to_region(1.0, 1.0, clip=False)
    shader = gpu.shader.from_builtin('IMAGE')
    batch = batch_for_shader(shader, 'TRI_FAN', {
        "pos": ((x0, y0), (x1, y0), (x1, y1), (x0, y1)),
        "texCoord": ((0, 0), (1, 0), (1, 1), (0, 1)),
    })
    gpu.state.blend_set('ALPHA')
    shader.uniform_sampler("image", texture)
    batch.draw(shader)
    gpu.state.blend_set('NONE')


def register():
    global _handle
    if _handle is None and not bpy.app.background:
        _handle = bpy.types.SpaceClipEditor.draw_handler_add(_draw, (), 'WINDOW', 'POST_PIXEL')


def unregister():
    global _handle
    if _handle is not None:
        bpy.types.SpaceClipEditor.draw_handler_remove(_handle, 'WINDOW')
        _handle = None
    _texture_cache.clear()
    _names.clear()
