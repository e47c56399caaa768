"""The clip's background with the subject taken out (a plate), and how unlike it each pixel is.

Where the camera stands or pans (turns on the spot), consecutive frames are related by a
homography, and laid into one frame's coordinates the frames' per-pixel median is the
background: the subject, which moves over it, is in the minority at every pixel. A pixel that
differs from the plate is likely subject. The key frames' colours cannot say that of a white
head in front of a green fence when white poles stand elsewhere in the frame (both models have
white); the plate can, since that pixel of the plate is green.

A plate only helps when the subject moved enough over the clip to leave every part of the
background at least half the time; a subject the camera follows at walking pace leaves some of
itself in the plate, and the caller checks that on the key frame (`standing_out`).
"""

import cv2
import numpy as np

_CORNERS = 100         # corners tracked between consecutive frames for their homography
_RANSAC_PX = 1.0       # working px: inlier distance of the homography fit
_MIN_INLIERS = 30      # fewer: the frames are not one rigid background (or too plain to tell)
_MIN_SAMPLES = 3       # plate pixels seen by fewer sampled frames are unknown
_MAX_AREA = 16         # a plate larger than this many frames: the camera travels, no plate
_MATCH_RADIUS = 2      # working px: the homography is not exact at the poles' edges
_SCALE = 6.0           # Lab units over which the evidence turns from background to subject


def _homography(previous_grey, grey):
    """The homography taking `previous_grey`'s pixels to `grey`'s, or None if no single one holds."""
    corners = cv2.goodFeaturesToTrack(previous_grey, _CORNERS, 0.01, 5)
    if corners is None or len(corners) < _MIN_INLIERS:
        return None
    moved, found, _ = cv2.calcOpticalFlowPyrLK(previous_grey, grey, corners, None, winSize=(11, 11), maxLevel=2)
    found = found.ravel() == 1
    if found.sum() < _MIN_INLIERS:
        return None
    matrix, inliers = cv2.findHomography(corners[found], moved[found], cv2.RANSAC, _RANSAC_PX)
    if matrix is None or inliers.sum() < _MIN_INLIERS:
        return None
    return matrix


def _median(stack):
    """Per pixel median of the finite samples along the first axis, NaN where fewer than
    _MIN_SAMPLES; a sort puts the NaNs last, several times faster than nanmedian."""
    counts = np.isfinite(stack[..., :1]).sum(axis=0)
    ordered = np.sort(stack, axis=0)
    low = np.take_along_axis(ordered, np.maximum((counts - 1) // 2, 0)[None], axis=0)[0]
    high = np.take_along_axis(ordered, np.minimum(counts // 2, len(stack) - 1)[None], axis=0)[0]
    median = (low + high) / 2
    median[counts[..., 0] < _MIN_SAMPLES] = np.nan
    return median


class BackgroundPlate:
    """A median plate of the clip at half the working scale, and where each frame lies on it."""

    def __init__(self, to_plate, plate, scale):
        # per frame: plate px -> the frame's working px (the plate is `scale` times coarser)
        up = np.diag([scale, scale, 1.0])
        self._from_plate = [up @ np.linalg.inv(m) for m in to_plate]
        # Each plate pixel's colour range over its neighbourhood: the homography is not exact at
        # the poles' edges, so a pixel matches the plate when its colour lies within the range of
        # the plate's colours near it (per channel; an erosion and a dilation, not a search).
        known = np.isfinite(plate[..., 0])
        reach = max(int(round(_MATCH_RADIUS / scale)), 1)
        window = np.ones((2 * reach + 1,) * 2, np.uint8)
        low = cv2.erode(np.where(known[..., None], plate, np.float32(1e4)), window)
        self._low = np.dstack([low, known.astype(np.float32)])  # one warp carries both
        self._high = cv2.dilate(np.where(known[..., None], plate, np.float32(-1e4)), window)

    @classmethod
    def from_frames(cls, frames, count, work_shape):
        """The plate of `count` frames (BGR uint8, in order) for the working scale `work_shape`,
        or None (see PlateBuilder)."""
        builder = PlateBuilder(count, work_shape)
        for image in frames:
            if not builder.add(image):
                return None
        return builder.plate()

    def difference(self, index, image):
        """Per pixel of frame `index` (BGR uint8 at the working scale), the Lab distance from its
        colour to the range of the plate's colours around it; NaN where the plate does not know
        the background."""
        to_frame = self._from_plate[index]
        warp = dict(dsize=image.shape[1::-1], flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT)
        low = cv2.warpPerspective(self._low, to_frame, borderValue=(1e4, 1e4, 1e4, 0), **warp)
        high = cv2.warpPerspective(self._high, to_frame, borderValue=(-1e4,) * 3, **warp)
        known = low[..., 3] > 0
        lab = cv2.cvtColor(image, cv2.COLOR_BGR2LAB).astype(np.float32)
        beyond = np.maximum(np.maximum(lab - high, low[..., :3] - lab), 0)
        distance = np.sqrt((beyond * beyond).sum(axis=2))
        distance[~known] = 0.0
        distance = cv2.GaussianBlur(distance, (0, 0), 1.0)
        distance[~known] = np.nan
        return distance


def standing_out(difference, mask, threshold):
    """Share of the mask's pixels that differ from the plate by more than `threshold` (unknown
    ones count as not): low when the subject stayed put long enough to be part of the plate."""
    if not mask.any():
        return 0.0
    return float((np.nan_to_num(difference[mask], nan=0.0) > threshold).sum() / mask.sum())


def log_odds(difference, threshold, gain):
    """Evidence for the subject in log-odds units: +gain well above `threshold`, -gain well
    below, 0 where the plate does not know the background."""
    odds = gain * np.tanh((np.nan_to_num(difference, nan=threshold) - threshold) / _SCALE)
    return odds.astype(np.float32)


class PlateBuilder:
    """Builds a BackgroundPlate one frame at a time (so a caller can show progress and stop).

    There is no plate when consecutive frames are not related by one homography (a moving
    camera seeing depth, a plain image) or the camera sweeps more than _MAX_AREA frames' area.
    Only `max_samples` frames, spread evenly, are kept for the median, so memory does not grow
    with the clip.
    """

    def __init__(self, count, work_shape, max_samples=15):
        self._sampled = set(np.linspace(0, count - 1, min(count, max_samples)).round().astype(int).tolist())
        # the plate is half the working scale: a background needs less detail than the cut, and
        # the pass over the clip and the median cost a quarter
        self._height, self._width = max(work_shape[0] // 2, 8), max(work_shape[1] // 2, 8)
        self._scale = work_shape[1] / self._width
        self._corners = np.float32([[0, 0], [self._width, 0], [self._width, self._height], [0, self._height]]).reshape(-1, 1, 2)
        self._low, self._high = np.zeros(2), np.array([self._width, self._height], float)
        self._to_first, self._samples, self._previous = [], [], None

    def add(self, image):
        """Take the next frame (BGR uint8, any size at least the plate's: `reduce_for` says how
        small it may be decoded); False when the clip turns out to have no plate."""
        size = (self._width, self._height)
        small = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
        grey = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY)
        if self._previous is None:
            self._to_first.append(np.eye(3))
        else:
            step = _homography(grey, self._previous)  # this frame's pixels -> the previous one's
            if step is None:
                return False
            self._to_first.append(self._to_first[-1] @ step)
            reach = cv2.perspectiveTransform(self._corners, self._to_first[-1])[:, 0]
            self._low = np.minimum(self._low, reach.min(axis=0))
            self._high = np.maximum(self._high, reach.max(axis=0))
            if np.prod(self._high - self._low) > _MAX_AREA * self._width * self._height:
                return False
        index = len(self._to_first) - 1
        if index in self._sampled:
            self._samples.append((index, cv2.cvtColor(small, cv2.COLOR_BGR2LAB)))
        self._previous = grey
        return True

    def plate(self):
        """The median plate of the frames taken, or None if none was."""
        if self._previous is None:
            return None
        low, high = np.floor(self._low), np.ceil(self._high)
        size = (int(high[0] - low[0]), int(high[1] - low[1]))
        shift = np.array([[1, 0, -low[0]], [0, 1, -low[1]], [0, 0, 1]])
        to_plate = [shift @ m for m in self._to_first]
        stack = np.empty((len(self._samples), size[1], size[0], 3), np.float32)
        inside = np.full((self._height, self._width), 255, np.uint8)
        for row, (index, lab) in enumerate(self._samples):
            stack[row] = cv2.warpPerspective(lab, to_plate[index], size, flags=cv2.INTER_LINEAR)
            seen = cv2.warpPerspective(inside, to_plate[index], size, flags=cv2.INTER_LINEAR) == 255
            stack[row][~seen] = np.nan
        return BackgroundPlate(to_plate, _median(stack), self._scale)

    def reduce_for(self, frame_shape):
        """The largest decode reduction (1 or 2) that keeps frames of `frame_shape` at least
        the plate's size (4 and 8 decode no faster here)."""
        return 2 if frame_shape[1] // 2 >= self._width and frame_shape[0] // 2 >= self._height else 1
