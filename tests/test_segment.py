"""Segmentation core and the headless `segment` command, on the DAVIS 2016 dog sequences."""

import json
import shutil
import subprocess
import threading

import cv2
import numpy as np
import pytest

from contour_mocap.bench.segmentation import DavisClip, jaccard, run_with_strokes
from contour_mocap.core import segment
from contour_mocap.core.errors import InputError
from contour_mocap.core.frames import FrameSource
from contour_mocap.core.segment import SegmentSettings, check_key_mask, propagate, trim_thin
from contour_mocap.core.segment_cache import MaskCache
from contour_mocap.core.segment_init import correct_mask, mask_from_box, rasterize_strokes
from contour_mocap.core.segment_run import SegmentRun, clip_plate

from conftest import DATA, REPO, data_path, ensure_registered

# Generous floors (bench/segmentation.py prints the real figures): regressions fail, noise does not.
FLOORS = {"dog": 0.85, "dog-agility": 0.77}


def frames_dir(sequence):
    return data_path("davis2016_480p", "JPEGImages", "480p", sequence)


def truth(sequence, name):
    path = data_path("davis2016_480p", "Annotations", "480p", sequence, f"{name}.png")
    return cv2.imread(str(path), cv2.IMREAD_GRAYSCALE) > 127


@pytest.fixture(scope="module")
def davis_j():
    """Mean J of each sequence propagated from its first ground-truth mask alone (run once)."""
    means = {}
    for sequence in FLOORS:
        source = FrameSource(frames_dir(sequence))
        keys = {0: truth(sequence, source.names[0])}
        frames = ((i, image) for i, _, image in source.frames())
        plate = clip_plate(source, SegmentSettings())
        scores = [jaccard(r.mask, truth(sequence, source.names[r.index]))
                  for r in propagate(frames, keys, plate=plate) if not r.key]
        assert len(scores) == len(source) - 1
        means[sequence] = float(np.mean(scores))
    return means


@pytest.mark.parametrize("sequence", sorted(FLOORS))
def test_davis_mean_j_floor(davis_j, sequence):
    assert davis_j[sequence] >= FLOORS[sequence]


def _run_into(cache_dir, source, keys, start, end, earlier_keys=()):
    run = SegmentRun(source, MaskCache(cache_dir), keys, start, end, store_keys=True, earlier_keys=earlier_keys)
    while run.step():
        pass
    return run.finish()


def _cache_bytes(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.glob("*.png"))}


def test_correction_changes_only_that_frame_and_later_up_to_the_next(tmp_path):
    source = FrameSource(frames_dir("dog"))
    first = truth("dog", source.names[0])
    _run_into(tmp_path, source, {0: first}, 0, 29)
    before = _cache_bytes(tmp_path)
    assert len(before) == 30
    # A later correction at 25 exists; correcting 12 re-propagates 12..24 only.
    _run_into(tmp_path, source, {25: truth("dog", source.names[25])}, 25, 29)
    after_key = _cache_bytes(tmp_path)
    corrected = truth("dog", source.names[12])
    _run_into(tmp_path, source, {12: corrected}, 12, 24, earlier_keys=[(0, first)])  # frame 0's colours count
    after = _cache_bytes(tmp_path)
    names = source.names
    assert all(after[f"{n}.png"] == before[f"{n}.png"] for n in names[:12])
    assert all(after[f"{n}.png"] == after_key[f"{n}.png"] for n in names[25:30])
    changed = [n for n in names[12:25] if after[f"{n}.png"] != before[f"{n}.png"]]
    assert names[12] in changed and len(changed) >= 10
    assert np.array_equal(cv2.imread(str(tmp_path / f"{names[12]}.png"), 0) > 127, corrected)
    assert sorted(p.stem for p in (tmp_path / "keys").glob("*.png")) == [names[0], names[12], names[25]]


def test_a_correction_repairs_the_frames_after_it():
    """A poor start (the first mask shrunk by 15 px) corrected on frame 10: frames before it are
    untouched, the frames after it follow the corrected mask."""
    source = FrameSource(frames_dir("dog"))
    poor = cv2.erode(truth("dog", source.names[0]).astype(np.uint8), np.ones((31, 31), np.uint8)) > 0
    plain = {r.index: r.mask for r in propagate(((i, im) for i, _, im in source.frames(0, 15)), {0: poor})}
    corrected = {0: poor, 10: truth("dog", source.names[10])}
    fixed = {r.index: r.mask for r in propagate(((i, im) for i, _, im in source.frames(0, 15)), corrected)}
    assert all(np.array_equal(plain[i], fixed[i]) for i in range(10))
    later = range(11, 16)
    before = np.mean([jaccard(plain[i], truth("dog", source.names[i])) for i in later])
    after = np.mean([jaccard(fixed[i], truth("dog", source.names[i])) for i in later])
    assert after > before + 0.05 and after > 0.8


def test_keep_strokes_correct_an_eroded_mask():
    image = cv2.imread(str(frames_dir("dog") / "00000.jpg"))
    gt = truth("dog", "00000")
    shrunk = cv2.erode(gt.astype(np.uint8), np.ones((31, 31), np.uint8)) > 0
    # Strokes derived from the ground truth, as an artist would scribble over the missed parts.
    missed = gt & ~shrunk
    skeleton_points = np.column_stack(np.nonzero(cv2.erode(missed.astype(np.uint8), np.ones((5, 5)))))[:, ::-1]
    keep = rasterize_strokes(gt.shape, [p[None] for p in skeleton_points[::40]], 6) & gt
    fixed = correct_mask(image, shrunk, keep=keep)
    assert jaccard(fixed, gt) > jaccard(shrunk, gt) + 0.1


def test_a_keep_stroke_apart_from_the_subject_keeps_the_subject():
    # The artist marks a second piece (far from the dog) as subject: the dog, which the strokes do
    # not touch, must stay (it did not: only pieces overlapping keep strokes were kept).
    image = cv2.imread(str(frames_dir("dog") / "00000.jpg"))
    gt = truth("dog", "00000")
    keep = np.zeros(gt.shape, np.uint8)
    cv2.circle(keep, (700, 400), 6, 1, -1)
    keep = keep > 0
    assert not (keep & gt).any()
    fixed = correct_mask(image, gt, keep=keep)
    assert (fixed & keep).sum() == keep.sum()
    assert jaccard(fixed, gt) > 0.75


def test_box_start_finds_the_dog():
    image = cv2.imread(str(frames_dir("dog") / "00000.jpg"))
    gt = truth("dog", "00000")
    ys, xs = np.nonzero(gt)
    mask = mask_from_box(image, (xs.min() - 8, ys.min() - 8, xs.max() + 8, ys.max() + 8))
    assert jaccard(mask, gt) > 0.7


@pytest.mark.parametrize("mask, message", [
    (np.zeros((480, 854), np.uint8), "empty"),
    (np.full((480, 854), 255, np.uint8), "covers the whole frame"),
    (np.full((240, 427), 255, np.uint8), "427x240 but the frames are 854x480"),
])
def test_bad_first_masks_are_named(mask, message):
    with pytest.raises(InputError, match=message):
        check_key_mask(mask, (480, 854, 3))


def test_no_frames_is_an_error(tmp_path):
    with pytest.raises(InputError, match="no frames"):
        FrameSource(tmp_path)


def test_unreadable_frame_fails_and_leaves_the_cache_alone(tmp_path):
    frames = tmp_path / "frames"
    frames.mkdir()
    for name in ("00000", "00001", "00002"):
        (frames / f"{name}.jpg").symlink_to(frames_dir("dog") / f"{name}.jpg")
    (frames / "00003.jpg").write_bytes(b"not a jpeg")
    out = tmp_path / "out"
    out.mkdir()
    sentinel = np.zeros((480, 854), np.uint8)
    sentinel[100:200, 100:200] = 255
    for name in ("00000", "00001", "00003"):
        cv2.imwrite(str(out / f"{name}.png"), sentinel)
    before = _cache_bytes(out)
    source = FrameSource(frames)
    with pytest.raises(InputError, match="00003.jpg"):
        _run_into(out, source, {0: truth("dog", "00000")}, 0, 3)
    assert _cache_bytes(out) == before
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == []


def test_wrong_size_frame_is_named():
    source = FrameSource(frames_dir("dog"))
    frames = [(0, source.read(0)), (1, cv2.resize(source.read(1), (427, 240)))]
    with pytest.raises(InputError, match="frame 1 is 427x240"):
        list(propagate(frames, {0: truth("dog", "00000")}))


def test_excluded_region_is_left_out_of_the_translation_mask():
    source = FrameSource(frames_dir("dog"))
    gt = truth("dog", "00000")
    ys, xs = np.nonzero(gt)
    tail = gt.copy()
    tail[:, xs.min() + (xs.max() - xs.min()) // 4:] = False  # the dog's rear quarter, tail side
    results = list(propagate(((i, im) for i, _, im in source.frames(0, 5)), {0: gt}, excluded={0: tail}))
    for result in results:
        assert not (result.translation & ~result.mask).any()
        left_out = result.mask & ~result.translation
        assert 0.05 * result.mask.sum() < left_out.sum() < 0.6 * result.mask.sum()


def _command(*args):
    return subprocess.run([str(REPO / "tools" / "contour-mocap"), "segment", *map(str, args)],
                          capture_output=True, text=True, timeout=300)


def test_command_writes_one_mask_per_frame(tmp_path):
    out = tmp_path / "masks"
    first = data_path("davis2016_480p", "Annotations", "480p", "dog-agility", "00000.png")
    tail = tmp_path / "tail.png"
    rear = cv2.imread(str(first), cv2.IMREAD_GRAYSCALE)
    rear[:, :560] = 0  # the dog's rear and tail, running left
    cv2.imwrite(str(tail), rear)
    done = _command("--frames", frames_dir("dog-agility"), "--init-mask", first, "--exclude-mask", tail,
                    "--out", out, "--start", 0, "--end", 5)
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert summary["frames"] == 6 and set(summary) >= {"frames", "seconds", "fps", "flagged"}
    assert sorted(p.name for p in out.glob("*.png")) == [f"{i:05d}.png" for i in range(6)]
    assert sorted(p.name for p in (out / "translation").glob("*.png")) == [f"{i:05d}.png" for i in range(6)]
    body = cv2.imread(str(out / "translation" / "00003.png"), cv2.IMREAD_GRAYSCALE) > 0
    whole = cv2.imread(str(out / "00003.png"), cv2.IMREAD_GRAYSCALE) > 0
    assert not (body & ~whole).any() and 0.4 * whole.sum() < body.sum() < 0.95 * whole.sum()
    second = cv2.imread(str(out / "00001.png"), cv2.IMREAD_UNCHANGED)
    assert second.dtype == np.uint8 and set(np.unique(second)) <= {0, 255}
    assert jaccard(second > 0, truth("dog-agility", "00001")) > 0.5


def test_command_reads_a_video(tmp_path):
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 25, (854, 480))
    for i in range(4):
        writer.write(cv2.imread(str(frames_dir("dog") / f"{i:05d}.jpg")))
    writer.release()
    out = tmp_path / "masks"
    done = _command("--frames", video, "--init-mask", data_path("davis2016_480p", "Annotations", "480p",
                                                                 "dog", "00000.png"), "--out", out)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.iterdir()) == [f"{i:05d}.png" for i in range(4)]


def test_command_edge_cut_picks_how_the_edge_is_decided(tmp_path):
    """`--refine-cut filter` writes the filter's masks (other than the graph cut's, both close to
    the truth); an unknown way is refused by name."""
    first = data_path("davis2016_480p", "Annotations", "480p", "dog", "00000.png")

    def second_mask(*option):
        out = tmp_path / "_".join(option or ("default",))
        done = _command("--frames", frames_dir("dog"), "--init-mask", first, "--out", out, "--end", 2, *option)
        assert done.returncode == 0, done.stderr
        return cv2.imread(str(out / "00002.png"), cv2.IMREAD_GRAYSCALE) > 0

    graph, filtered = second_mask(), second_mask("--refine-cut", "filter")
    assert (graph != filtered).any()
    assert min(jaccard(graph, truth("dog", "00002")), jaccard(filtered, truth("dog", "00002"))) > 0.8
    refused = _command("--frames", frames_dir("dog"), "--init-mask", first, "--out", tmp_path / "no",
                       "--refine-cut", "watershed")
    assert refused.returncode != 0 and "refine-cut" in refused.stderr


def test_command_reports_a_wrong_size_mask(tmp_path):
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.full((10, 10), 255, np.uint8))
    out = tmp_path / "masks"
    done = _command("--frames", frames_dir("dog"), "--init-mask", small, "--out", out)
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [
        f"contour_mocap: error: the init mask {small} is 10x10 but the frames are 854x480"]
    assert not out.exists()


def test_a_subject_leaving_the_frame_is_flagged():
    """The first dog frame panned 60 px per frame to the left until the dog has left it."""
    source = FrameSource(frames_dir("dog"))
    image, gt = source.read(0), truth("dog", source.names[0])

    def panned(i):
        return cv2.warpAffine(image, np.float32([[1, 0, -60 * i], [0, 1, 0]]), (854, 480))

    results = list(propagate(((i, panned(i)) for i in range(12)), {0: gt}))
    assert [r.flagged for r in results[:4]] == [False] * 4
    assert "leaving the frame" in " ".join(r.flag for r in results[5:9])
    assert all(r.flag.startswith("subject lost") and not r.mask.any() for r in results[10:])


def _working_scale(mask, settings=SegmentSettings()):
    size = (round(mask.shape[1] * settings.work_scale), round(mask.shape[0] * settings.work_scale))
    return cv2.resize(mask.astype(np.float32), size, interpolation=cv2.INTER_AREA) > 0.5


def test_trimming_thin_parts_keeps_thin_legs_and_drops_a_one_pixel_strip():
    """dog-agility's thin, blurred legs at the working scale survive; a line one pixel thick
    attached to the dog (an edge's mixed pixels) is cut back to within reach of the body."""
    settings = SegmentSettings()
    source = FrameSource(frames_dir("dog-agility"))
    for name in source.names[::4]:
        mask = _working_scale(truth("dog-agility", name))
        kept = trim_thin(mask, settings.thin_width, settings.thin_reach)
        assert not (kept & ~mask).any()
        assert kept.sum() >= 0.995 * mask.sum()
        ys, xs = np.nonzero(mask)
        strip = mask.copy()
        strip[int(np.median(ys)), :] = True  # through the body, across the whole frame
        trimmed = trim_thin(strip, settings.thin_width, settings.thin_reach)
        cols = np.flatnonzero(trimmed.any(axis=0))
        assert cols[0] >= xs.min() - settings.thin_reach - 1 and cols[-1] <= xs.max() + settings.thin_reach + 1


@pytest.mark.parametrize("refine_cut", ["filter", "graph"])
def test_edge_refinement_moves_only_the_output_edge_near_it_and_towards_the_truth(refine_cut):
    """The second, finer cut (either way of deciding it) changes each frame's output only within
    `refine_band` outside the coarse cut's edge, never the propagation (the same flags, the same
    coarse cut to refine on the next frame), and on dog-agility's blurred legs it scores closer
    to the ground truth."""
    source = FrameSource(frames_dir("dog-agility"))
    keys = {0: truth("dog-agility", source.names[0])}
    refined_settings = SegmentSettings(refine_cut=refine_cut)
    coarse_settings = SegmentSettings(refine_scale=0.0)
    assert refined_settings.refine_scale > refined_settings.work_scale

    def run(settings):
        frames = ((i, image) for i, _, image in source.frames(0, 12))
        return [r for r in propagate(frames, keys, settings, plate=clip_plate(source, settings)) if not r.key]

    refined, coarse = run(refined_settings), run(coarse_settings)
    band = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * int(refined_settings.refine_band) + 5,) * 2)
    gains = []
    for fine, plain in zip(refined, coarse):
        assert fine.flag == plain.flag
        assert not (fine.mask & ~(cv2.dilate(plain.mask.astype(np.uint8), band) > 0)).any()
        assert (fine.mask != plain.mask).any()
        answer = truth("dog-agility", source.names[fine.index])
        gains.append(jaccard(fine.mask, answer) - jaccard(plain.mask, answer))
    assert np.mean(gains) > 0.005



def test_the_finer_cut_brings_back_lower_legs_the_coarse_cut_lost(tmp_path):
    """The rendered Horse Walk: dark lower legs and hooves on dark ground, 3-5 px across at the
    working scale, which the coarse cut drops. The finer cut may move the edge `refine_band` px
    either side of the coarse one; at 24 px it misses a quarter fewer of the legs' pixels (the
    lower 45 % of the horse) than at 8 (12,164 against 15,986 over 15 frames), its J not lower."""
    from contour_mocap.bench import datasets
    from contour_mocap.bench.segmentation import DatasetClip

    ensure_registered()
    clip = DatasetClip(datasets.build("gltf:Horse.glb:Walk", tmp_path, DATA, 16, (854, 480)).root)
    keys = {0: clip.truth(0)}

    def missed_legs_and_j(settings):
        frames = ((i, image) for i, _, image in clip.source.frames())
        missed, scores = 0, []
        for result in propagate(frames, keys, settings, plate=clip_plate(clip.source, settings)):
            if result.key:
                continue
            answer = clip.truth(result.index)
            rows = np.flatnonzero(answer.any(axis=1))
            legs = np.zeros_like(answer)
            legs[int(rows[0] + 0.55 * (rows[-1] - rows[0])):] = True
            missed += int((answer & ~result.mask & legs).sum())
            scores.append(jaccard(result.mask, answer))
        return missed, float(np.mean(scores))

    assert SegmentSettings().refine_band > 8
    wide, narrow = missed_legs_and_j(SegmentSettings()), missed_legs_and_j(SegmentSettings(refine_band=8.0))
    assert wide[0] <= 0.85 * narrow[0], (wide, narrow)
    assert wide[1] >= narrow[1], (wide, narrow)

def test_bad_edge_refinement_settings_are_named():
    with pytest.raises(InputError, match="refine_scale"):
        SegmentSettings(refine_scale=1.5)
    with pytest.raises(InputError, match="refine_band"):
        SegmentSettings(refine_band=1.0)
    with pytest.raises(InputError, match="correction_inset"):
        SegmentSettings(correction_inset=-1.0)
    with pytest.raises(InputError, match="refine_cut"):
        SegmentSettings(refine_cut="watershed")
    with pytest.raises(InputError, match="refine_radius"):
        SegmentSettings(refine_radius=0.5)


@pytest.fixture(scope="module")
def demo_footage(tmp_path_factory):
    """30 frames of the demo footage (the default dog before a horizon) at full size, rendered here."""
    from contour_mocap.bench import datasets

    ensure_registered()
    return datasets.build("demo", tmp_path_factory.mktemp("segment_demo"), DATA, 30, (854, 480))


def test_the_cut_does_not_creep_along_the_horizon(demo_footage):
    """The anti-aliased horizon is greyish like the dog: without trimming thin parts, a strip
    along it grew from the dog's back by a band's width every frame (here up to 1214 pixels
    further than 5 % of the frame from the dog, mean J 0.947)."""
    images = [demo_footage.read_image(i) for i in range(len(demo_footage))]
    truths = [demo_footage.read_mask(i) for i in range(len(demo_footage))]
    scores, far = [], []
    for result in propagate(enumerate(images), {0: truths[0]}):
        if result.key:
            continue
        gt = truths[result.index]
        distance = cv2.distanceTransform((~gt).astype(np.uint8), cv2.DIST_L2, 5)
        far.append(int((result.mask & (distance > 0.05 * max(gt.shape))).sum()))
        scores.append(jaccard(result.mask, gt))
    assert max(far) <= 50, far
    assert np.mean(scores) >= 0.93


def test_the_cut_does_not_creep_up_the_frame_edge_as_the_dog_leaves():
    """dog-agility's last frames: the dog runs out at the left edge, past a blurred white pole
    and a hedge that look like its coat. Relocation used to slide the edge-cut mask up onto them
    (7-11 working px a frame) and the cut followed along the border (frames 22-24: 728-3614,
    4182-7064 and 6908-20496 pixels further than 5 % of the frame from the dog over three
    seeds, mean J 0.67-0.71); then 24, 1048-1452 and 417, mean J 0.77-0.78; with the background
    plate (step 15) 24, 1039-1469 and 412, mean J 0.82."""
    source = FrameSource(frames_dir("dog-agility"))
    keys = {0: truth("dog-agility", source.names[0])}
    frames = ((i, image) for i, _, image in source.frames(0, 24))
    far, scores = [], []
    for result in propagate(frames, keys, plate=clip_plate(source, SegmentSettings())):
        if result.index < 22:
            continue
        gt = truth("dog-agility", source.names[result.index])
        distance = cv2.distanceTransform((~gt).astype(np.uint8), cv2.DIST_L2, 5)
        far.append(int((result.mask & (distance > 0.05 * gt.shape[1])).sum()))
        scores.append(jaccard(result.mask, gt))
    assert len(scores) == 3
    assert max(far) <= 2500, far
    assert np.mean(scores) >= 0.74, scores


@pytest.fixture
def opencv_threads():
    """Sets OpenCV's thread count for a test (which decides whether frames are finished on
    worker threads) and puts it back after."""
    before = cv2.getNumThreads()
    yield cv2.setNumThreads
    cv2.setNumThreads(before)


def test_frames_finished_on_worker_threads_are_the_same_to_the_pixel(opencv_threads, monkeypatch):
    """With more than one OpenCV thread each frame's finer edge cut runs on worker threads
    while the next frames are propagated; masks, translation masks and flags are those of the
    one-thread run, key frames (a correction on frame 6, which changes the colour model) and
    an excluded region included."""
    source = FrameSource(frames_dir("dog"))
    first = truth("dog", source.names[0])
    keys = {0: first, 6: truth("dog", source.names[6])}
    tail = first.copy()
    tail[:, np.nonzero(first)[1].min() + 60:] = False
    settings = SegmentSettings()
    plate = clip_plate(source, settings)
    refined_on = set()
    refine = segment.refine_edges

    def refine_recording_its_thread(*args):
        refined_on.add(threading.current_thread().name)
        return refine(*args)

    monkeypatch.setattr(segment, "refine_edges", refine_recording_its_thread)

    def run(threads):
        opencv_threads(threads)
        assert segment.finish_in_parallel(settings) == (threads > 1)
        frames = ((i, image) for i, _, image in source.frames(0, 11))
        return list(propagate(frames, keys, settings, excluded={0: tail}, plate=plate))

    alone = run(1)
    assert refined_on == {threading.main_thread().name}
    refined_on.clear()
    beside = run(2)
    assert refined_on and threading.main_thread().name not in refined_on
    assert [r.index for r in beside] == list(range(12))
    assert [r.key for r in beside] == [r.key for r in alone] == [i in keys for i in range(12)]
    for one, two in zip(alone, beside):
        assert np.array_equal(one.mask, two.mask) and np.array_equal(one.translation, two.translation)
        assert one.flag == two.flag


def test_an_error_on_a_frame_comes_after_every_frame_before_it(opencv_threads):
    """A bad frame stops the run only once the frames before it, still being finished on
    worker threads, have been handed out: the operator keeps those when a run fails."""
    opencv_threads(2)
    source = FrameSource(frames_dir("dog"))
    frames = [(i, source.read(i)) for i in range(5)] + [(5, cv2.resize(source.read(5), (427, 240)))]
    results = propagate(iter(frames), {0: truth("dog", "00000")})
    seen = []
    with pytest.raises(InputError, match="frame 5 is 427x240"):
        for result in results:
            seen.append(result.index)
    assert seen == [0, 1, 2, 3, 4]


def test_a_stroke_correction_teaches_only_its_interior_colours():
    """horsejump-high, corrected on frame 20 with keep/remove dabs placed from the ground truth
    (as bench.segmentation does): the corrected mask's edge mixes the horse with the sand, and
    learned whole it let the sand in over frames 25-36 (J 0.66-0.84). Learned from deeper than
    `correction_inset` the frames after it stay at 0.79-0.87 (mean 0.78 -> 0.84 over 21-39);
    the frames before the correction do not change."""
    clip = DavisClip("horsejump-high")
    whole = run_with_strokes(clip, 20, SegmentSettings(correction_inset=0.0))
    inner = run_with_strokes(clip, 20, SegmentSettings())
    assert SegmentSettings().correction_inset > 0
    assert [inner[i] for i in range(1, 20)] == [whole[i] for i in range(1, 20)]
    after = range(21, 40)
    assert np.mean([inner[i] for i in after]) >= np.mean([whole[i] for i in after]) + 0.03


def test_a_run_stopped_early_keeps_its_frames_and_no_worker_threads(tmp_path, opencv_threads):
    """Esc in the operator: `finish()` after some steps commits exactly the frames handed out
    and stops the threads still finishing later frames."""
    opencv_threads(2)
    source = FrameSource(frames_dir("dog"))
    run = SegmentRun(source, MaskCache(tmp_path), {0: truth("dog", "00000")}, 0, 30)
    while run.done < 8:
        assert run.step()
    assert any(t.name.startswith("contour_mocap") for t in threading.enumerate())
    assert run.finish()["frames"] == 8
    assert sorted(p.name for p in tmp_path.glob("*.png")) == [f"{i:05d}.png" for i in range(8)]
    assert not any(t.name.startswith("contour_mocap") for t in threading.enumerate())


def test_numpy_blas_runs_on_one_thread_while_a_propagation_runs_and_gets_its_count_back(blas_counts):
    """The filter's densities would otherwise spread over both cores and spin on the second."""
    source = FrameSource(frames_dir("dog"))
    frames = ((i, image) for i, _, image in source.frames(0, 3))
    run = propagate(frames, {0: truth("dog", "00000")}, SegmentSettings(refine_cut="filter"))
    seen = []
    for result in run:
        seen.append(blas_counts())
        if result.index == 2:
            break
    run.close()
    assert seen == [[1] * len(seen[0])] * 3
    assert blas_counts() == [2] * len(seen[0])
