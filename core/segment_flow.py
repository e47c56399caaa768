"""Moving the previous frame's mask onto the next frame along dense optical flow (DIS).

Flow is computed from the new frame back to the previous one, so every pixel of the new frame
looks up where it came from and the moved mask has no holes from forward splatting.
"""

import cv2
import numpy as np


class MaskWarper:
    """Warps masks between consecutive frames of one size (grey images at the working scale)."""

    def __init__(self, shape, preset=cv2.DISOPTICAL_FLOW_PRESET_FAST):
        self._dis = cv2.DISOpticalFlow_create(preset)
        height, width = shape
        self._grid_x, self._grid_y = np.meshgrid(
            np.arange(width, dtype=np.float32), np.arange(height, dtype=np.float32))

    def warp(self, previous_grey, grey, *masks):
        """The masks (float32 0..1, previous frame) as seen in the new frame, as float32 0..1,
        and the flow's length per pixel of the new frame (how far each pixel moved)."""
        flow = self._dis.calc(grey, previous_grey, None)
        map_x = self._grid_x + flow[..., 0]
        map_y = self._grid_y + flow[..., 1]
        moved = [cv2.remap(m, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
                 for m in masks]
        return moved, cv2.magnitude(flow[..., 0], flow[..., 1])
