"""Segmentation benchmark on DAVIS 2016 (dog, dog-agility): J per sequence and per frame, speed, memory.

Protocol (issue 3): key frame 0 from the ground truth, propagate with no other help, score every
later frame with IoU (DAVIS "J"). Then the same with one correction every 20 frames, simulated
by handing the ground-truth mask of frames 20, 40, ... as key frames (scored over the frames
that were not corrected). Speed: the whole loop (JPEG decode + segmentation) at 854x480, with
OpenCV on one thread and on all threads.

    .venv/bin/python -m bench.segmentation [--json out.json] [--sequences dog dog-agility]
"""

import argparse
import json
import resource
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from contour_mocap.core.frames import FrameSource
from contour_mocap.core.segment import SegmentSettings, propagate

DAVIS = Path(__file__).resolve().parent.parent.parent / "shared" / "data" / "davis2016_480p"


def ground_truth(sequence, name):
    return cv2.imread(str(DAVIS / "Annotations" / "480p" / sequence / f"{name}.png"), cv2.IMREAD_GRAYSCALE) > 127


def jaccard(a, b):
    union = np.logical_or(a, b).sum()
    return 1.0 if union == 0 else float(np.logical_and(a, b).sum() / union)


def run(sequence, correction_every=0, settings=SegmentSettings()):
    """Per-frame J of the non-key frames, seconds of the loop, and the flagged frames."""
    source = FrameSource(DAVIS / "JPEGImages" / "480p" / sequence)
    keys = {0: ground_truth(sequence, source.names[0])}
    if correction_every:
        for index in range(correction_every, len(source), correction_every):
            keys[index] = ground_truth(sequence, source.names[index])
    frames = ((i, image) for i, _, image in source.frames())
    per_frame, flagged = {}, []
    start = time.perf_counter()
    for result in propagate(frames, keys, settings):
        if not result.key:
            per_frame[result.index] = jaccard(result.mask, ground_truth(sequence, source.names[result.index]))
        if result.flagged:
            flagged.append(result.index)
    seconds = time.perf_counter() - start
    return per_frame, seconds, len(source), flagged


def speed(sequence, threads, settings):
    """Frames per second of decode + segmentation (ground-truth reads excluded)."""
    cv2.setNumThreads(threads)
    source = FrameSource(DAVIS / "JPEGImages" / "480p" / sequence)
    keys = {0: ground_truth(sequence, source.names[0])}
    frames = ((i, image) for i, _, image in source.frames())
    start = time.perf_counter()
    count = sum(1 for _ in propagate(frames, keys, settings))
    return count / (time.perf_counter() - start)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, help="write the figures to this file")
    parser.add_argument("--sequences", nargs="+", default=["dog", "dog-agility"])
    parser.add_argument("--work-scale", type=float, default=SegmentSettings().work_scale)
    args = parser.parse_args(argv)
    settings = SegmentSettings(work_scale=args.work_scale)
    all_threads = cv2.getNumThreads()
    report = {"settings": settings.__dict__, "sequences": {}}
    for sequence in args.sequences:
        cv2.setNumThreads(1)
        per_frame, seconds, count, flagged = run(sequence, 0, settings)
        corrected, _, _, flagged_corrected = run(sequence, 20, settings)
        figures = {
            "frames": count,
            "mean_j": float(np.mean(list(per_frame.values()))),
            "mean_j_corrected_every_20": float(np.mean(list(corrected.values()))),
            "per_frame_j": {str(k): round(v, 4) for k, v in per_frame.items()},
            "per_frame_j_corrected_every_20": {str(k): round(v, 4) for k, v in corrected.items()},
            "flagged": flagged,
            "flagged_corrected_every_20": flagged_corrected,
            "fps_one_thread": speed(sequence, 1, settings),
            "fps_all_threads": speed(sequence, all_threads, settings),
            "threads_all": all_threads,
        }
        report["sequences"][sequence] = figures
        print(f"{sequence}: mean J {figures['mean_j']:.3f} (corrected every 20: "
              f"{figures['mean_j_corrected_every_20']:.3f}), {figures['fps_one_thread']:.1f} fps one thread, "
              f"{figures['fps_all_threads']:.1f} fps {all_threads} threads, flagged {flagged}")
        print("  per-frame J: " + " ".join(f"{v:.2f}" for v in per_frame.values()))
        print("  corrected:   " + " ".join(f"{v:.2f}" for v in corrected.values()))
    report["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak memory (RSS of the process): {report['peak_rss_mib']:.0f} MiB")
    if args.json:
        args.json.write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
