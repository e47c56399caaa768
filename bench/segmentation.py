"""Segmentation benchmark on DAVIS 2016 (dog, dog-agility, horsejump-high) or built dataset folders: J per sequence and per frame, speed, memory.

Protocol (issue 3): key frame 0 from the ground truth, propagate with no other help, score every
later frame with IoU (DAVIS "J"). Then with one correction every 20 frames, simulated two ways
and scored over the frames that were not corrected: (a) the ground-truth mask of frames 20,
40, ... handed in as key frames; (b) as an artist would: on frames 20, 40, ... the propagated
mask is corrected with keep/remove strokes (dabs of 4 px radius on the interior of each missed
or wrongly included region larger than 50 px, at most 3 per region, placed from the ground
truth) and re-propagated from there. Speed: the whole loop (JPEG decode + segmentation) at
854x480, OpenCV on one thread and on all threads, wall clock and process CPU time.
horsejump-high is not used for tuning: it checks that a change is not fitted to the dogs.
Propagation is chaotic (a small change early moves every later frame), so `--seeds N` repeats
the first-mask-only run with N seeds of the colour models' sampling and k-means and prints the
mean and range; a change smaller than that range is noise. `--dataset FOLDER` scores a built
dataset folder (bench/datasets/contract.py, e.g. bench_out/datasets/demo) the same way, from
its initial frame on, in place of the DAVIS sequences.

    .venv/bin/python -m bench.segmentation [--json out.json] [--sequences dog dog-agility horsejump-high]
        [--dataset FOLDER ...] [--seeds 3] [--thin-width 1] [--work-scale 0.35] [--refine-scale 0.7] [--refine-cut graph]
"""

import argparse
import json
import resource
import sys
import time
from pathlib import Path

import cv2
import dataclasses

import numpy as np

from contour_mocap.bench.datasets.contract import Dataset
from contour_mocap.core.frames import FrameSource, reduced
from contour_mocap.core.segment import REFINE_CUTS, SegmentSettings, propagate
from contour_mocap.core.segment_init import correct_mask
from contour_mocap.core.segment_run import clip_plate

DAVIS = Path(__file__).resolve().parent.parent.parent / "shared" / "data" / "davis2016_480p"


class DavisClip:
    """A DAVIS 2016 sequence: its frames (a FrameSource) and ground-truth masks by frame index."""

    def __init__(self, sequence):
        self.name = sequence
        self.source = FrameSource(DAVIS / "JPEGImages" / "480p" / sequence)

    def truth(self, index):
        path = DAVIS / "Annotations" / "480p" / self.name / f"{self.source.names[index]}.png"
        return cv2.imread(str(path), cv2.IMREAD_GRAYSCALE) > 127


class DatasetFrames:
    """A built dataset's frames from its initial frame on, read like a FrameSource."""

    def __init__(self, dataset):
        self.dataset = dataset
        self.names = list(dataset.meta["frames"])[dataset.initial_frame:]

    def __len__(self):
        return len(self.names)

    def read(self, index, reduce=1):
        return reduced(self.dataset.read_image(self.dataset.initial_frame + index), reduce)

    def frames(self, start=0, end=None, reduce=1):
        last = len(self) - 1 if end is None else min(end, len(self) - 1)
        for index in range(start, last + 1):
            yield index, self.names[index], self.read(index, reduce)


class DatasetClip:
    """A built dataset folder (images and ground-truth masks listed in its dataset.json)."""

    def __init__(self, folder):
        dataset = Dataset.open(folder)
        self.name = str(folder)
        self.source = DatasetFrames(dataset)
        self._dataset = dataset

    def truth(self, index):
        return self._dataset.read_mask(self._dataset.initial_frame + index)


def jaccard(a, b):
    union = np.logical_or(a, b).sum()
    return 1.0 if union == 0 else float(np.logical_and(a, b).sum() / union)


def outline_length(mask):
    """Length (px) of every outline of a bool mask, holes' included."""
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    return sum(cv2.arcLength(contour, True) for contour in contours)


def run(clip, correction_every=0, settings=SegmentSettings()):
    """Per-frame J of the non-key frames, seconds of the loop, the flagged frames, and per
    frame the mask's outline length over the ground truth's: J does not see a ragged outline
    or a closed gap between legs, and the tracker does (docs/segmentation.md, step 20)."""
    source = clip.source
    keys = {0: clip.truth(0)}
    if correction_every:
        for index in range(correction_every, len(source), correction_every):
            keys[index] = clip.truth(index)
    frames = ((i, image) for i, _, image in source.frames())
    per_frame, outlines, flagged = {}, {}, []
    start = time.perf_counter()
    for result in propagate(frames, keys, settings, plate=clip_plate(source, settings)):
        if not result.key:
            truth = clip.truth(result.index)
            per_frame[result.index] = jaccard(result.mask, truth)
            outlines[result.index] = outline_length(result.mask) / max(outline_length(truth), 1.0)
        if result.flagged:
            flagged.append(result.index)
    seconds = time.perf_counter() - start
    return per_frame, seconds, len(source), flagged, outlines


def strokes_from_truth(mask, truth, min_area=50, per_region=3, radius=4):
    """Keep and remove dabs an artist would put on the regions the mask gets wrong."""
    dabs = []
    for wrong in (truth & ~mask, mask & ~truth):
        canvas = np.zeros(mask.shape, np.uint8)
        count, labels, stats, _ = cv2.connectedComponentsWithStats(wrong.astype(np.uint8), connectivity=8)
        for region in range(1, count):
            if stats[region, cv2.CC_STAT_AREA] < min_area:
                continue
            inside = cv2.distanceTransform((labels == region).astype(np.uint8), cv2.DIST_L2, 3)
            for _ in range(per_region):
                y, x = np.unravel_index(np.argmax(inside), inside.shape)
                if inside[y, x] < radius:
                    break
                cv2.circle(canvas, (int(x), int(y)), radius, 1, -1)
                cv2.circle(inside, (int(x), int(y)), 4 * radius, 0, -1)
        dabs.append(canvas > 0)
    return dabs


def run_with_strokes(clip, every=20, settings=SegmentSettings()):
    """Per-frame J of the uncorrected frames with a stroke correction every `every` frames."""
    source = clip.source
    key, start, per_frame, earlier = clip.truth(0), 0, {}, []
    plate = clip_plate(source, settings)
    while start < len(source):
        stop = min(start + every, len(source) - 1)
        frames = ((i, image) for i, _, image in source.frames(start, stop))
        history = [(i, source.read(i), mask) for i, mask in earlier]  # as the operator's re-run does
        earlier.append((start, key))
        for result in propagate(frames, {start: key}, settings, earlier_keys=history, plate=plate):
            if result.index == stop and stop == start + every:
                truth = clip.truth(stop)
                keep, remove = strokes_from_truth(result.mask, truth)
                key = correct_mask(source.read(stop), result.mask, keep, remove)
            elif not result.key:
                per_frame[result.index] = jaccard(result.mask, clip.truth(result.index))
        if stop != start + every:
            break
        start = stop
    return per_frame


def speed(clip, threads, settings):
    """Frames per second of decode + segmentation, the plate's pass over the clip included
    (ground-truth reads excluded)."""
    cv2.setNumThreads(threads)
    source = clip.source
    keys = {0: clip.truth(0)}
    frames = ((i, image) for i, _, image in source.frames())
    start, cpu = time.perf_counter(), time.process_time()
    count = sum(1 for _ in propagate(frames, keys, settings, plate=clip_plate(source, settings)))
    return count / (time.perf_counter() - start), count / (time.process_time() - cpu)


def resident_mib():
    """Current resident memory of this process (Linux /proc), MiB."""
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * resource.getpagesize() / 2 ** 20


def memory_with_length(clip, repeats=4, settings=SegmentSettings()):
    """Resident memory after one pass over the clip and after `repeats` passes (a longer clip)."""
    source = clip.source

    def frames():
        for repeat in range(repeats):
            for index, _, image in source.frames():
                yield repeat * len(source) + index, image

    keys = {0: clip.truth(0)}
    after = {}
    for result in propagate(frames(), keys, settings):
        if result.index + 1 in (len(source), repeats * len(source)):
            after[result.index + 1] = resident_mib()
    return after


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, help="write the figures to this file")
    parser.add_argument("--sequences", nargs="+", default=["dog", "dog-agility", "horsejump-high"])
    parser.add_argument("--dataset", nargs="+", type=Path, default=[],
                        help="built dataset folders (dataset.json) to score instead of the DAVIS sequences")
    parser.add_argument("--work-scale", type=float, default=SegmentSettings().work_scale)
    parser.add_argument("--refine-scale", type=float, default=SegmentSettings().refine_scale,
                        help="scale of the edge's second cut (step 16; 0: none)")
    parser.add_argument("--refine-cut", choices=REFINE_CUTS, default=SegmentSettings().refine_cut,
                        help="how the edge's second cut decides (step 20): a filter of the colours, or GrabCut")
    parser.add_argument("--thin-width", type=int, default=SegmentSettings().thin_width,
                        help="working px below which parts far from the body are trimmed (1: no trimming)")
    parser.add_argument("--no-plate", action="store_true", help="without the background plate (step 15)")
    parser.add_argument("--seeds", type=int, default=1,
                        help="repeat the first-mask-only run with this many seeds (mean and range)")
    args = parser.parse_args(argv)
    settings = SegmentSettings(work_scale=args.work_scale, refine_scale=args.refine_scale, refine_cut=args.refine_cut,
                               thin_width=args.thin_width, plate=not args.no_plate)
    all_threads = cv2.getNumThreads()
    report = {"settings": settings.__dict__, "sequences": {}}
    clips = [DatasetClip(folder) for folder in args.dataset] or [DavisClip(s) for s in args.sequences]
    for clip in clips:
        sequence = clip.name
        cv2.setNumThreads(1)
        per_frame, seconds, count, flagged, outlines = run(clip, 0, settings)
        seeded = [float(np.mean(list(per_frame.values())))]
        for seed in range(1, args.seeds):
            other = run(clip, 0, dataclasses.replace(settings, seed=seed))[0]
            seeded.append(float(np.mean(list(other.values()))))
        corrected, _, _, flagged_corrected, _ = run(clip, 20, settings)
        stroked = run_with_strokes(clip, 20, settings)
        one_wall, one_cpu = speed(clip, 1, settings)
        all_wall, all_cpu = speed(clip, all_threads, settings)
        figures = {
            "frames": count,
            "mean_j": float(np.mean(list(per_frame.values()))),
            "mean_j_by_seed": seeded,
            "mean_outline_ratio": float(np.mean(list(outlines.values()))),
            "mean_j_corrected_every_20": float(np.mean(list(corrected.values()))),
            "mean_j_strokes_every_20": float(np.mean(list(stroked.values()))),
            "per_frame_j": {str(k): round(v, 4) for k, v in per_frame.items()},
            "per_frame_j_corrected_every_20": {str(k): round(v, 4) for k, v in corrected.items()},
            "per_frame_j_strokes_every_20": {str(k): round(v, 4) for k, v in stroked.items()},
            "flagged": flagged,
            "flagged_corrected_every_20": flagged_corrected,
            "fps_one_thread": one_wall,
            "fps_one_thread_cpu": one_cpu,
            "fps_all_threads": all_wall,
            "fps_all_threads_cpu": all_cpu,
            "threads_all": all_threads,
        }
        report["sequences"][sequence] = figures
        print(f"{sequence}: mean J {figures['mean_j']:.3f}; one correction every 20 frames: "
              f"{figures['mean_j_corrected_every_20']:.3f} (ground-truth mask), "
              f"{figures['mean_j_strokes_every_20']:.3f} (strokes); flagged {flagged}")
        print(f"  outline length over the ground truth's: {figures['mean_outline_ratio']:.3f} (mean over frames)")
        if len(seeded) > 1:
            print(f"  mean J over {len(seeded)} seeds: {np.mean(seeded):.3f} ({min(seeded):.3f}-{max(seeded):.3f})")
        print(f"  speed: {one_wall:.1f} fps one thread ({one_cpu:.1f} by CPU time), "
              f"{all_wall:.1f} fps {all_threads} threads ({all_cpu:.1f} by CPU time)")
        print("  per-frame J:           " + " ".join(f"{v:.2f}" for v in per_frame.values()))
        print("  with GT mask every 20: " + " ".join(f"{v:.2f}" for v in corrected.values()))
        print("  with strokes every 20: " + " ".join(f"{v:.2f}" for v in stroked.values()))
    memory = memory_with_length(clips[0], settings=settings)
    report["resident_mib_by_frames"] = memory
    print("resident memory by frames segmented: " + ", ".join(f"{n}: {m:.0f} MiB" for n, m in memory.items()))
    report["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak memory (RSS of the process): {report['peak_rss_mib']:.0f} MiB")
    if args.json:
        args.json.write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
