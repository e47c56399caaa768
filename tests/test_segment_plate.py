"""The background plate (core/segment_plate.py) on the DAVIS dogs: what it separates, when it is
trusted, and what it adds to the propagation."""

import cv2
import numpy as np

from contour_mocap.core.frames import FrameSource
from contour_mocap.core.segment import SegmentSettings, propagate, work_shape_of
from contour_mocap.core.segment_plate import BackgroundPlate, standing_out
from contour_mocap.core.segment_cache import MaskCache
from contour_mocap.core.segment_run import SegmentRun, clip_plate

from test_segment import frames_dir, jaccard, truth

SETTINGS = SegmentSettings()


def _plate_and_differences(sequence):
    source = FrameSource(frames_dir(sequence))
    shape = work_shape_of(source.read(0).shape, SETTINGS)
    plate = BackgroundPlate.from_frames((image for _, _, image in source.frames()), len(source), shape)
    assert plate is not None
    for index, name, image in source.frames():
        small = cv2.resize(image, shape[::-1], interpolation=cv2.INTER_AREA)
        mask = cv2.resize(truth(sequence, name).astype(np.uint8), shape[::-1], interpolation=cv2.INTER_AREA) > 0
        yield plate.difference(index, small), mask


def test_the_dog_stands_out_from_the_plate_of_a_panning_clip():
    """dog-agility: the camera pans a little as the dog runs through the poles. On every frame
    the dog's pixels differ from the plate (their median Lab distance beyond the plate's colours
    is 23.9 on the least clear frame, 38.7 typical) while the background around it matches (the
    ring's median 15.7 at most, 7.8 typical; the setting's threshold is 10)."""
    inside, around = [], []
    for difference, mask in _plate_and_differences("dog-agility"):
        ring = (cv2.dilate(mask.astype(np.uint8), np.ones((15, 15), np.uint8)) > 0) & ~mask
        inside.append(np.nanmedian(difference[mask]))
        around.append(np.nanmedian(difference[ring]))
    assert len(inside) == 25
    assert min(inside) > 2 * SETTINGS.plate_threshold, inside
    assert np.median(around) < SETTINGS.plate_threshold and max(around) < 2 * SETTINGS.plate_threshold, around


def test_a_dog_the_camera_follows_at_walking_pace_is_partly_in_the_plate():
    """dog: the dog walks slowly and the camera follows it, so the median keeps some of it; the
    share of its first mask standing out (0.67) is below the setting's 0.75 and the plate is not
    used, while dog-agility's (0.85) is above it."""
    shares = {}
    for sequence in ("dog", "dog-agility"):
        difference, mask = next(_plate_and_differences(sequence))
        shares[sequence] = standing_out(difference, mask, SETTINGS.plate_threshold)
    assert shares["dog"] < SETTINGS.plate_share <= shares["dog-agility"], shares


def test_the_plate_brings_back_the_parts_the_key_colours_cannot_tell():
    """dog-agility's white head and chest in front of a green fence, with white poles elsewhere:
    the key frame's colours leave them neutral and the cut lost them at the poles. With the plate
    (its odds in the cut and in relocation) the mean J is 0.840 against 0.821 (seeds 0-2:
    0.843-0.844 against 0.813-0.817)."""
    source = FrameSource(frames_dir("dog-agility"))
    keys = {0: truth("dog-agility", source.names[0])}
    means = {}
    for use in (True, False):
        settings = SegmentSettings(plate=use)
        frames = ((i, image) for i, _, image in source.frames())
        scores = [jaccard(r.mask, truth("dog-agility", source.names[r.index]))
                  for r in propagate(frames, keys, settings, plate=clip_plate(source, settings)) if not r.key]
        means[use] = float(np.mean(scores))
    assert means[True] > means[False], means
    assert means[True] >= 0.83, means


def test_frames_without_one_background_motion_have_no_plate():
    """Noise frames share no background: no homography holds, so there is no plate, and the
    propagation runs on the colours alone."""
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (96, 128, 3), dtype=np.uint8) for _ in range(4)]
    assert BackgroundPlate.from_frames(iter(frames), len(frames), (48, 64)) is None


def test_a_run_reads_the_background_first_and_counts_it_in_its_progress(tmp_path):
    """SegmentRun (the operator's and the command's loop) reads every frame of the clip for the
    plate, one per step, makes the plate in one more, then segments; its progress counts both
    passes."""
    source = FrameSource(frames_dir("dog-agility"))
    run = SegmentRun(source, MaskCache(tmp_path), {0: truth("dog-agility", source.names[0])}, 0, 5)
    phases = []
    while run.step():
        phases.append((run.reading_background, run.progress))
    summary = run.finish()
    assert [reading for reading, _ in phases] == [True] * len(source) + [False] * 7
    assert [progress for _, progress in phases] == list(range(1, len(source) + 1)) + list(range(len(source), len(source) + 7))
    assert run.progress == run.progress_total == len(source) + 6
    assert summary["frames"] == 6 and len(list(tmp_path.glob("*.png"))) == 6


def test_frames_decoded_at_half_size_match_the_full_decode_halved():
    """The plate's pass decodes frames at half size (cheaper for JPEG); they are the full frame
    halved to within a few levels."""
    source = FrameSource(frames_dir("dog"))
    half, full = source.read(0, reduce=2), source.read(0)
    assert half.shape == (full.shape[0] // 2, full.shape[1] // 2, 3)
    halved = cv2.resize(full, half.shape[1::-1], interpolation=cv2.INTER_AREA)
    assert np.abs(half.astype(int) - halved).mean() < 3


def test_relocation_follows_the_plate_where_the_colours_cannot_tell():
    """A grey subject on a grey background: the key frame's colours say nothing (the same log
    ratio everywhere), so relocation alone keeps the moved mask where it is. With the plate's odds
    (the subject stands out from it 6 px right of and 4 px above the moved mask) it moves the
    mask there, as the cut reads the same evidence."""
    from contour_mocap.core.segment import relocate
    from contour_mocap.core.segment_colour import ColourModel

    image = np.full((120, 160, 3), 128, np.uint8)
    key = np.zeros((120, 160), bool)
    key[40:80, 50:100] = True
    colour = ColourModel()
    colour.learn(image, key)
    assert np.ptp(colour.log_ratio(image)) == 0
    odds = np.full((120, 160), -1.0, np.float32)
    odds[36:76, 56:106] = 1.0
    assert relocate(image, key, colour, 0.0, SETTINGS) == (0, 0)
    assert relocate(image, key, colour, 0.0, SETTINGS, odds) == (6, -4)
