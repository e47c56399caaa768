"""Subject segmentation: GrabCut propagated frame to frame from artist-checked key frames.

Each frame starts from the previous frame's mask moved along the optical flow (segment_flow).
That moved mask becomes GrabCut's trimap: sure subject well inside (where the key frames'
colours agree), sure background well outside, probable in a band around the edge. GrabCut runs
on a crop around the subject at a working scale, on an image of features that carry the key
frames' colour histogram, with the subject's colour model frozen to the one learned on key
frames (segment_colour) and the background's learned from the frame's sure background.
The cut is cleaned (specks, holes, pieces far from the moved mask) and flagged when the subject
looks lost. Key frames (the first frame, the artist's corrections) replace the cut outright.
"""

from dataclasses import dataclass, replace
from functools import partial

import cv2
import numpy as np

from .blas_threads import one_blas_thread
from .errors import InputError
from .in_order import InOrder
from .segment_colour import RNG_SEED, ColourModel, fit_gmm
from .segment_edge import filtered_labels
from .segment_flow import MaskWarper
from .segment_plate import log_odds, standing_out

# How the finer cut decides the edge (`SegmentSettings.refine_cut`; every entry point offers these)
REFINE_CUTS = ("filter", "graph")


@dataclass(frozen=True)
class SegmentSettings:
    """Tuning of the propagation; distances are in pixels of the full-size frame."""

    work_scale: float = 0.35        # GrabCut and flow run at this fraction of the frame size
    refine_scale: float = 0.7       # each cut's edge cut again at this scale (`refine_edges`; off if <= work_scale)
    refine_band: float = 24.0       # ... within this many px either side of it (lower legs the coarse cut lost)
    refine_cut: str = "graph"       # ... by "graph" (GrabCut) or "filter" (`segment_edge`: faster, J higher, tracks worse)
    refine_radius: float = 7.0      # ... the filter smoothing its colours over this radius along the frame's edges
    refine_hold: float = 3.0        # ... against a pull (log-odds) towards the coarse cut's side, full
    refine_hold_px: float = 7.0     # ... this many px from the coarse edge (near it the colours decide)
    inner_radius: float = 8.0       # sure subject: the moved mask eroded by this much
    outer_radius: float = 32.0      # sure background: beyond the moved mask dilated by this much
    motion_gain: float = 3.0        # ... plus this times the subject's speed (px/frame): fast
    max_outer_radius: float = 96.0  # motion makes the flow, so the moved mask, less certain
    crop_margin: float = 24.0       # sure background kept around the band (the background's colours)
    edge_reach: float = 16.0        # frame-border pixels further than this from the moved mask: sure background
    keep: str = "overlapping"       # "overlapping": pieces mostly inside the moved mask; "largest"
    anchor_radius: float = 4.0      # pieces of the cut mostly within this of the moved mask stay
    thin_width: int = 3             # working px: parts of the cut thinner than this are appendages ...
    thin_reach: int = 3             # ... kept only within this many working px of the thicker body
    fill_holes: bool = True
    max_hole_fraction: float = 0.02  # holes larger than this fraction of the frame stay open
    lost_shrink: float = 0.3        # cut smaller than this fraction of the moved mask: lost
    jump_fraction: float = 0.5      # centroid moved more than this times the subject's size: lost
    flow_preset: int = cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST
    relocate: bool = True           # shift the moved mask onto the key frames' colours if clearly better
    relocate_reach: float = 16.0    # px searched around the moved mask, plus twice the speed
    relocate_margin: float = 0.02   # agreement gain (per mask pixel, -1..1 scale) needed to move
    correction_inset: float = 6.0   # key frames after the first teach subject colours from deeper than this
    seed: int = RNG_SEED            # of the colour models' sampling and k-means: same seed, same masks
    plate: bool = True              # the clip's background plate adds evidence (camera still or panning)
    plate_threshold: float = 10.0   # Lab distance beyond the plate's colours above which a pixel leans to the subject
    plate_gain: float = 1.0         # log-odds the plate adds at most (the colour ratio spans about -5..5)
    plate_share: float = 0.75       # used only when this share of the first key mask stands out from it

    def __post_init__(self):
        if not 0.1 <= self.work_scale <= 1.0:
            raise InputError(f"work_scale must be within 0.1..1, got {self.work_scale}")
        if not 0.0 <= self.refine_scale <= 1.0:
            raise InputError(f"refine_scale must be within 0..1 (0: no refinement), got {self.refine_scale}")
        if self.refine_band < 2:
            raise InputError("refine_band must be at least 2 pixels")
        if self.refine_cut not in REFINE_CUTS:
            raise InputError(f"refine_cut must be {' or '.join(map(repr, REFINE_CUTS))}, got {self.refine_cut!r}")
        if self.refine_radius < 1 or self.refine_hold_px <= 0 or self.refine_hold < 0:
            raise InputError("refine_radius must be at least 1 pixel, refine_hold_px positive and refine_hold not negative")
        if self.correction_inset < 0:
            raise InputError(f"correction_inset must not be negative, got {self.correction_inset}")
        if self.keep not in ("overlapping", "largest"):
            raise InputError(f"keep must be 'overlapping' or 'largest', got {self.keep!r}")
        if self.inner_radius < 1 or self.outer_radius < 1:
            raise InputError("inner_radius and outer_radius must be at least 1 pixel")

    def work(self, distance):
        """A full-frame distance in whole pixels of the working scale (at least 1)."""
        return max(int(round(distance * self.work_scale)), 1)


@dataclass
class FrameMask:
    """The result for one frame: full-size bool masks, and why the frame was flagged, if it was."""

    index: int
    mask: np.ndarray
    translation: np.ndarray  # mask without the excluded region (e.g. the tail)
    key: bool = False
    flag: str = ""           # empty when the frame looks fine

    @property
    def flagged(self):
        return bool(self.flag)


def check_key_mask(mask, shape, what="the first frame's mask"):
    """A usable key mask as bool, or an InputError saying what is wrong with it."""
    mask = np.asarray(mask)
    if mask.ndim == 3:
        mask = mask[..., 0] if mask.shape[2] < 3 else mask[..., :3].max(axis=2)
    if mask.shape != tuple(shape[:2]):
        raise InputError(
            f"{what} is {mask.shape[1]}x{mask.shape[0]} but the frames are {shape[1]}x{shape[0]}")
    mask = mask > (127 if mask.dtype == np.uint8 else 0.5)
    area = int(mask.sum())
    if area == 0:
        raise InputError(f"{what} is empty: it marks no subject pixel")
    if area > 0.99 * mask.size:
        raise InputError(f"{what} covers the whole frame: it leaves no background to learn from")
    return mask


def _disc(radius):
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


@dataclass
class Trimap:
    """A crop around the moved mask and GrabCut's labels of it (`cv2.GC_*`)."""

    box: tuple               # (y0, y1, x0, x1) of the crop in the frame
    labels: np.ndarray       # uint8: sure / probable subject and background
    signed_distance: np.ndarray  # px to the moved mask's edge, positive inside

    def sure(self, label):
        return self.labels == label

    def background_sample(self):
        """The pixels the background's GMM is fitted on: this frame's sure background near the
        subject (it changes as the camera moves, and the band may hold subject), or the whole
        band's background side when that is too thin; None when there is none to learn from."""
        sure = self.sure(cv2.GC_BGD)
        if sure.sum() < 64:
            sure = sure | self.sure(cv2.GC_PR_BGD)
        return sure if sure.sum() >= 8 else None


def trimap(image, prior, colour, settings, radius):
    """The trimap of `image` (working scale) from the moved mask `prior` (bool), the band
    `radius` working px wide outside it; None when every pixel would be subject, or none."""
    height, width = prior.shape
    rows = np.flatnonzero(prior.any(axis=1))
    cols = np.flatnonzero(prior.any(axis=0))
    margin = radius + settings.work(settings.crop_margin)
    y0, y1 = max(rows[0] - margin, 0), min(rows[-1] + margin + 1, height)
    x0, x1 = max(cols[0] - margin, 0), min(cols[-1] + margin + 1, width)
    prior_c = prior[y0:y1, x0:x1]
    # Distances to the moved mask's edge give the trimap's rings in two O(n) passes.
    inside = cv2.distanceTransform(np.pad(prior_c, 1, constant_values=True).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]
    outside = cv2.distanceTransform((~prior_c).astype(np.uint8), cv2.DIST_L2, 5)
    ratio = colour.log_ratio(image[y0:y1, x0:x1])
    # The moved mask speaks through the sure pixels. (Making strong key-frame colours sure too
    # helped dog-agility a little and broke dog, whose coat is the colour of the dry grass.)
    labels = np.full(prior_c.shape, cv2.GC_BGD, np.uint8)
    labels[outside <= radius] = cv2.GC_PR_BGD
    labels[prior_c] = cv2.GC_PR_FGD
    labels[(inside > settings.work(settings.inner_radius)) & (ratio > 0)] = cv2.GC_FGD
    # The graph has no pixels beyond the frame, so a region glued to the frame's border pays for
    # half a boundary; the border itself is background except where the moved mask reaches it.
    border = np.zeros(prior_c.shape, bool)
    border[:, 0], border[:, -1] = x0 == 0, x1 == width
    border[0], border[-1] = border[0] | (y0 == 0), border[-1] | (y1 == height)
    labels[border & (outside > settings.work(settings.edge_reach))] = cv2.GC_BGD
    is_subject = (labels == cv2.GC_FGD) | (labels == cv2.GC_PR_FGD)
    if is_subject.all() or not is_subject.any():
        return None
    return Trimap((y0, y1, x0, x1), labels, inside - outside)


def _in_frame(crop_mask, box, shape):
    y0, y1, x0, x1 = box
    result = np.zeros(shape, bool)
    result[y0:y1, x0:x1] = crop_mask
    return result


def _decided(decide, image, prior, colour, settings, radius, odds=None):
    """The cut of `image` (bool, the frame's shape) from the moved mask `prior` by `decide`,
    shared by GrabCut and the filter: the trimap with a band `radius` px wide, this frame's
    background GMM from its sure background (it changes as the camera moves, and the band may
    hold subject; the subject's model is the key frames', frozen), then
    `decide(crop, features, region, background_gmm)`, which labels the crop (bool) or gives
    None. `prior` itself when the trimap has nothing to decide, None when there is no
    background to learn from or `decide` gave None."""
    region = trimap(image, prior, colour, settings, radius)
    if region is None:
        return prior
    sample = region.background_sample()
    if sample is None:  # the band fills the frame: no background to learn from
        return None
    y0, y1, x0, x1 = region.box
    crop = np.ascontiguousarray(image[y0:y1, x0:x1])
    features = colour.features(crop, None if odds is None else odds[y0:y1, x0:x1])
    subject = decide(crop, features, region, fit_gmm(features[sample], seed=settings.seed))
    return None if subject is None else _in_frame(subject, region.box, prior.shape)


def cut(image, prior, colour, settings, speed=0.0, odds=None):
    """GrabCut of one frame (working scale) from the moved mask `prior` (bool); returns bool,
    or None when GrabCut cannot run on the frame's colours.

    `speed` (full-frame px per frame) widens the band where the cut may move the edge; `odds`
    (per pixel of `image`, or None) is extra subject evidence for the feature image (the
    background plate's)."""

    def grabcut(crop, features, region, background_gmm):
        # With both models frozen GrabCut decides the probable pixels from colour and edges alone.
        labels = region.labels
        try:
            cv2.grabCut(features, labels, None, background_gmm, colour.subject_gmm.copy(), 1, cv2.GC_EVAL_FREEZE_MODEL)
        except cv2.error:  # a degenerate colour model (GrabCut asserts on it): no cut for this frame
            return None
        return (labels == cv2.GC_FGD) | (labels == cv2.GC_PR_FGD)

    radius = settings.work(min(settings.outer_radius + settings.motion_gain * speed, settings.max_outer_radius))
    return _decided(grabcut, image, prior, colour, settings, radius, odds)


def refine_edges(image, mask, colour, settings):
    """The full-size mask of the working-scale cut `mask` (bool) cut again at `refine_scale`
    within `refine_band` px of its edge, or None when it cannot be cut there.

    The propagation needs the coarse working scale: at 0.5 instead of 0.35 the whole cut lets
    in background of the subject's colour (sand under a horse, grass by a dog) that GrabCut's
    smoothness held back at the coarser grid, and propagation carries it on (DAVIS dog-agility
    J 0.813 -> 0.765, horsejump-high 0.822 -> 0.786). The edge it finds is 3 full-frame px a
    working pixel, though: thin legs and hooves drop out and gaps between legs close. A second
    cut at the finer scale, allowed to move the edge only within the band (the subject's own
    colour model, its sure interior the coarse cut eroded by half the band), gets the detail
    back without the leaks (docs/segmentation.md, step 16). `refine_cut="filter"` makes that cut
    a filter of the colours (core/segment_edge, step 20): higher J on every benchmark clip but
    DAVIS dog and about twice the segmentation's speed, but its ragged outlines and closed leg
    gaps track worse, so GrabCut stays the default. Only the output is refined; the next frame
    is still propagated from the coarse cut."""
    fine = replace(settings, work_scale=settings.refine_scale, outer_radius=settings.refine_band,
                   inner_radius=settings.refine_band / 2, motion_gain=0.0)
    shape = work_shape_of(image.shape, fine)
    prior = _resized(mask, shape)
    # The filter scores the same on a bilinear resize, 1.6 ms a frame cheaper; the graph cut's
    # figures (the tracker's ten-seed ones too) were measured on the area average.
    graph = settings.refine_cut == "graph"
    small = cv2.resize(image, shape[::-1], interpolation=cv2.INTER_AREA if graph else cv2.INTER_LINEAR)
    result = (cut if graph else _filtered_cut)(small, prior, colour, fine)
    if result is None:
        return None
    return _resized(tidied(result, prior, fine), image.shape[:2])


def _filtered_cut(image, prior, colour, settings):
    """`cut`'s result by the filter of core/segment_edge instead of GrabCut (the finer cut's
    scale in `settings`, its refine_* for the filter)."""

    def filtered(crop, features, region, background_gmm):
        return filtered_labels(crop, features, region.sure(cv2.GC_FGD), region.sure(cv2.GC_BGD),
                               region.signed_distance, colour.subject_gmm, background_gmm,
                               settings.work(settings.refine_radius), settings.refine_hold,
                               settings.refine_hold_px * settings.work_scale)

    return _decided(filtered, image, prior, colour, settings, settings.work(settings.outer_radius))


def _resized(mask, shape):
    """A mask (bool, or float 0..1) as bool at (height, width) `shape`, its edge interpolated."""
    levels = mask.astype(np.uint8) * 255 if mask.dtype == bool else np.rint(mask * 255).astype(np.uint8)
    return cv2.resize(levels, shape[::-1], interpolation=cv2.INTER_LINEAR) > 127


def relocate(image, prior, colour, speed, settings, odds=None):
    """The shift (dx, dy) that puts the moved mask best over subject-coloured pixels.

    Optical flow loses fast, blurred limbs and lets the mask slide onto the background; the key
    frames' colours say where the subject is, and `odds` (the background plate's log-odds per
    pixel, or None) where the background is not: the same evidence the cut reads. The mask
    moves only if that agrees clearly better.
    """
    reach = settings.work(min(settings.relocate_reach + 2 * speed, settings.max_outer_radius))
    height, width = prior.shape
    rows = np.flatnonzero(prior.any(axis=1))
    cols = np.flatnonzero(prior.any(axis=0))
    y0, y1, x0, x1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    template = prior[y0:y1, x0:x1].astype(np.float32)
    evidence = np.tanh(cv2.GaussianBlur(colour.evidence(image, odds), (0, 0), 1.5) / 2.0)
    padded = cv2.copyMakeBorder(evidence, reach, reach, reach, reach, cv2.BORDER_CONSTANT, value=-1.0)
    window = padded[y0:y1 + 2 * reach, x0:x1 + 2 * reach]
    scores = cv2.matchTemplate(window, template, cv2.TM_CCORR)
    stay = scores[reach, reach]
    best = np.unravel_index(np.argmax(scores), scores.shape)
    gain = (scores[best] - stay) / template.sum()
    if gain < settings.relocate_margin:
        return (0, 0)
    return (int(best[1] - reach), int(best[0] - reach))


def touches_edge(mask):
    return bool(mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())


def _shifted(image, shift):
    dx, dy = shift
    matrix = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(image, matrix, image.shape[::-1], flags=cv2.INTER_NEAREST,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def trim_thin(mask, width, reach):
    """`mask` without its parts thinner than `width` px that lie further than `reach` px from
    the thicker body (pixels of the mask's own scale; a width below 2 trims nothing).

    At the working scale a part one or two pixels thick is made of mixed pixels (an edge's
    anti-aliasing, a blurred boundary between two background colours) that can look like the
    subject; attached to the silhouette it survives the clean-up, and since the next frame's
    band follows the carried mask, it grows by a band's width every frame (a strip along the
    horizon across the whole frame). Real thin parts (legs, tail, ears) are thicker than that
    at the working scale, or end within `reach` of the body.
    """
    if width < 2:
        return mask
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (width, width))
    body = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, kernel)
    return mask & (cv2.dilate(body, _disc(reach)) > 0)


def clean(mask, anchor, settings):
    """Drop specks and pieces away from `anchor` (bool), fill small holes."""
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if count <= 1:
        return mask
    areas = stats[1:, cv2.CC_STAT_AREA]
    inside = np.bincount(labels[anchor], minlength=count)[1:]
    if settings.keep == "largest":
        keep = np.zeros(count - 1, bool)
        keep[np.argmax(areas)] = True
    else:
        keep = (inside >= 0.5 * areas) & (areas >= 0.05 * areas.max())
        keep[np.argmax(inside)] = True
    mask = np.isin(labels, 1 + np.flatnonzero(keep))
    if settings.fill_holes:
        mask = fill_holes(mask, settings.max_hole_fraction)
    return mask


def tidied(result, prior, settings):
    """A cut trimmed of thin parts and cleaned, the pieces kept by where the moved mask `prior`
    lay (within `anchor_radius` of it)."""
    result = trim_thin(result, settings.thin_width, settings.thin_reach)
    anchor = cv2.dilate(prior.astype(np.uint8), _disc(settings.work(settings.anchor_radius))) > 0
    return clean(result, anchor, settings)


def fill_holes(mask, max_fraction):
    """Background pieces enclosed by the subject and smaller than max_fraction of the frame."""
    count, labels, stats, _ = cv2.connectedComponentsWithStats((~mask).astype(np.uint8), connectivity=4)
    height, width = mask.shape
    x, y, w, h, area = (stats[1:, i] for i in range(5))
    enclosed = (x > 0) & (y > 0) & (x + w < width) & (y + h < height) & (area < max_fraction * mask.size)
    if not enclosed.any():
        return mask
    return mask | np.isin(labels, 1 + np.flatnonzero(enclosed))


def _centroid(mask):
    ys, xs = np.nonzero(mask)
    return np.array([xs.mean(), ys.mean()])


def lost_reason(result, prior, frame_shape, key_area, settings):
    """Why the cut of a frame cannot be trusted ('' when it can); all masks at one scale."""
    area, prior_area = int(result.sum()), int(prior.sum())
    if prior_area == 0:
        return "subject lost: the moved mask left the frame or vanished"
    if area < settings.lost_shrink * prior_area:
        return "subject lost: the cut shrank to almost nothing"
    size = np.sqrt(prior_area)
    if np.linalg.norm(_centroid(result) - _centroid(prior)) > settings.jump_fraction * size:
        return "subject lost: the mask jumped"
    if touches_edge(result) and area < 0.5 * key_area:
        return "subject leaving the frame"
    return ""


class Propagator:
    """Segments frames in order, each from the one before; key frames reset it.

    Holds only the previous frame at the working scale, so memory does not grow with the clip.
    `plate` is the clip's BackgroundPlate at the working scale (`work_shape_of`), or None.
    """

    def __init__(self, frame_shape, settings=SegmentSettings(), plate=None):
        self.settings = settings
        self._plate = plate
        self._plate_trusted = None  # decided on the first key frame
        self._earlier = []          # earlier key frames waiting to be learned: (index, small, mask)
        self.frame_shape = tuple(frame_shape[:2])
        self.work_shape = work_shape_of(self.frame_shape, settings)
        self._warper = MaskWarper(self.work_shape, settings.flow_preset)
        self._colour = ColourModel(settings.seed)
        self._grey = None
        self._mask = None       # float32 0..1, working scale
        self._excluded = None   # float32 0..1, working scale
        self._key_area = 0

    def _small(self, image, interpolation=cv2.INTER_AREA):
        return cv2.resize(image, self.work_shape[::-1], interpolation=interpolation)

    def _full(self, small):
        return _resized(small, self.frame_shape)

    def _odds(self, index, small, key_mask=None):
        """The plate's log-odds for this frame, or None when there is no plate or the first key
        frame showed the subject partly in it (it moved too little)."""
        if self._plate is None or self._plate_trusted is False:
            return None
        difference = self._plate.difference(index, small)
        if self._plate_trusted is None:
            share = standing_out(difference, key_mask, self.settings.plate_threshold)
            self._plate_trusted = share >= self.settings.plate_share
            if not self._plate_trusted:
                return None
        return log_odds(difference, self.settings.plate_threshold, self.settings.plate_gain)

    def _check_frame(self, index, image):
        if image is None or image.ndim != 3 or image.shape[:2] != self.frame_shape:
            got = "nothing" if image is None else f"{image.shape[1]}x{image.shape[0]}"
            raise InputError(f"frame {index} is {got}, expected {self.frame_shape[1]}x{self.frame_shape[0]}")

    def learn_colours(self, index, image, mask):
        """Add an artist-checked frame from elsewhere in the clip to the colour models only. It
        is learned with the next key frame, once that has said whether the plate is trusted, so
        every key's samples carry the plate's evidence alike."""
        self._check_frame("of an earlier key", image)
        mask = check_key_mask(mask, self.frame_shape, "the mask of an earlier key frame")
        self._earlier.append((index, self._small(image), self._small(mask.astype(np.float32)) > 0.5))

    def _learn(self, small, mask, odds):
        """The first key frame teaches all its subject colours; a later one (a correction) only
        those deeper than `correction_inset` inside its mask. The first has to teach the thin,
        blurred parts' colours too; a correction's edge is its least certain part (set by
        strokes and a re-cut, or blurred), and its mixed edge colours made later frames leak
        (docs/segmentation.md, step 17)."""
        inset = 0 if self._colour.empty else int(round(self.settings.correction_inset * self.settings.work_scale))
        self._colour.learn(small, mask, odds, inset)

    def key(self, index, image, mask, excluded=None):
        """An artist-checked frame: its mask is taken as is and teaches the colour model."""
        self._check_frame(index, image)
        mask = check_key_mask(mask, self.frame_shape, f"the mask of key frame {index}")
        small = self._small(image)
        small_mask = self._small(mask.astype(np.float32))
        odds = self._odds(index, small, small_mask > 0.5)  # the first key decides the plate's trust
        for earlier_index, earlier_small, earlier_mask in self._earlier:
            self._learn(earlier_small, earlier_mask, self._odds(earlier_index, earlier_small))
        self._earlier = []
        self._learn(small, small_mask > 0.5, odds)
        self._grey = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY)
        self._mask = small_mask
        self._key_area = float((small_mask > 0.5).sum())
        if excluded is not None:
            excluded = np.asarray(excluded)
            if excluded.shape[:2] != self.frame_shape:
                raise InputError(f"the excluded region of frame {index} is not the frame's size")
            self._excluded = self._small((excluded > 0).astype(np.float32))
        translation = mask if self._excluded is None else mask & ~self._full(self._excluded)
        return FrameMask(index, mask, translation, key=True)

    def step(self, index, image):
        """Segment the next frame from the previous one. The working-scale cut, which the next
        frame starts from, is made now; returns the function (no arguments) that finishes the
        frame's FrameMask from it (see `_finished`)."""
        if self._mask is None:
            raise InputError("segmentation needs a key frame (a first mask) before propagating")
        self._check_frame(index, image)
        small = self._small(image)
        grey = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY)
        moved = [self._mask] if self._excluded is None else [self._mask, self._excluded]
        moved, flow_length = self._warper.warp(self._grey, grey, *moved)
        prior = moved[0] > 0.5
        # how fast the subject moves, full-frame px per frame (its fast parts: limbs, tail)
        speed = float(np.percentile(flow_length[prior], 90)) / self.settings.work_scale if prior.any() else 0.0
        odds = self._odds(index, small) if prior.any() else None
        # A mask cut off by the frame's edge is not the subject's shape: sliding it along the edge
        # onto subject-coloured background (a blurred pole, a hedge) crept up a band a frame.
        if self.settings.relocate and prior.any() and not touches_edge(prior):
            shift = relocate(small, prior, self._colour, speed, self.settings, odds)
            if shift != (0, 0):
                moved = [_shifted(m, shift) for m in moved]
                prior = moved[0] > 0.5
        reason, refine = "", False
        if not prior.any():
            result, reason = prior, lost_reason(prior, prior, self.work_shape, self._key_area, self.settings)
            carried = self._mask  # hold the last position: the subject may come back
        else:
            result = cut(small, prior, self._colour, self.settings, speed, odds)
            refine = result is not None and self.settings.refine_scale > self.settings.work_scale
            if result is None:
                result = prior
                reason = "GrabCut could not cut this frame: the moved mask was kept"
            result = tidied(result, prior, self.settings)
            reason = reason or lost_reason(result, prior, self.work_shape, self._key_area, self.settings)
            if reason.startswith("subject lost"):
                result = prior  # the moved mask is a better guess than a collapsed cut
                refine = False
            carried = result.astype(np.float32)
        self._grey = grey
        self._mask = carried
        if self._excluded is not None:
            self._excluded = moved[1]
        return partial(self._finished, index, image, result, refine, self._excluded, reason)

    def _finished(self, index, image, result, refine, excluded, reason):
        """The frame's FrameMask from its working-scale cut `result`: the edge cut again at the
        finer scale when `refine`. Reads only the key frames' colour model, which `key` alone
        changes, so it may run on another thread until the next key frame."""
        full = refine_edges(image, result, self._colour, self.settings) if refine else None
        if full is None:
            full = self._full(result)
        translation = full if excluded is None else full & ~self._full(excluded)
        return FrameMask(index, full, translation, flag=reason)


def work_shape_of(frame_shape, settings):
    """(height, width) of the working scale for frames of `frame_shape`."""
    height, width = frame_shape[:2]
    return (max(int(round(height * settings.work_scale)), 8), max(int(round(width * settings.work_scale)), 8))


def propagate(frames, keys, settings=SegmentSettings(), excluded=None, until_next_key=False,
              earlier_keys=(), progress=None, total=None, plate=None):
    """Yield a FrameMask for each (index, image) of `frames`, in order.

    `keys` maps frame index -> artist-checked mask; the first frame must be one. `excluded`
    maps key frame index -> a region left out of the translation mask (the tail), carried along
    with the subject. `earlier_keys` are (index, image, mask) of key frames before the first,
    learned into the colour models (a re-run from a correction keeps what the artist checked
    before it). With `until_next_key` the run stops before the next key frame after the
    first (re-propagating a correction leaves the frames from the next correction on alone).
    `plate`: the clip's BackgroundPlate at the working scale (its frame indices as in `frames`).
    Stopping early is the caller's: stop iterating, everything yielded is final. With more than
    one OpenCV thread (`finish_in_parallel`) each frame is finished on worker threads while the
    next are cut; the results are the same.
    """
    results = _propagated(frames, keys, settings, excluded or {}, until_next_key, earlier_keys, plate)
    try:
        for count, result in enumerate(results):
            yield result
            if progress is not None:
                progress(count + 1, total)
    finally:
        results.close()


# Finishing a frame (the finer cut) costs about one and a half times its propagation (dog: 34
# against 24 ms), so with one worker the propagation waits for it; two keep both busy.
FINISHING_WORKERS = 2


def finish_in_parallel(settings):
    """Whether frames are finished on worker threads: only when there is a finer edge cut to
    make and OpenCV may use more than one thread (`cv2.setNumThreads(1)` keeps the whole
    segmentation on one)."""
    return settings.refine_scale > settings.work_scale and cv2.getNumThreads() > 1


def _propagated(frames, keys, settings, excluded, until_next_key, earlier_keys, plate):
    """propagate's FrameMasks: each frame's working-scale cut in turn here, its finishing on
    worker threads (core/in_order) while the next frames are cut.

    numpy's BLAS is held to one thread until the run ends (core.blas_threads): the filter's
    colour densities are matrix products too small to gain from threads, and OpenBLAS spread
    them over both cores and then spun on the second, so a run on one OpenCV thread took twice
    its wall clock in CPU time, for no gain in speed."""
    propagator = None
    with one_blas_thread(), InOrder(finish_in_parallel(settings), workers=FINISHING_WORKERS) as finishing:
        try:
            for index, image in frames:
                if propagator is None:
                    if index not in keys:
                        raise InputError(f"the first frame to segment ({index}) has no mask to start from")
                    if image is None or np.asarray(image).ndim != 3:
                        raise InputError(f"frame {index} is not a colour image")
                    propagator = Propagator(image.shape, settings, plate)
                    for earlier_index, earlier_image, earlier_mask in earlier_keys:
                        propagator.learn_colours(earlier_index, earlier_image, earlier_mask)
                elif until_next_key and index in keys:
                    break
                if index in keys:
                    yield from finishing.drain()  # a key changes the colours the frames before it are finished with
                    finishing.add_result(propagator.key(index, image, keys[index], excluded.get(index)))
                else:
                    finishing.add(propagator.step(index, image))
                yield from finishing.ready()
        except Exception:
            yield from finishing.drain()  # the frames cut before an error are whole
            raise
        yield from finishing.drain()
    if propagator is None:
        raise InputError("there are no frames to segment")
