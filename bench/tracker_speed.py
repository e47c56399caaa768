"""Speed and accuracy of the paper's tracker (core/paper_tracker.py) on one thread.

The Quaternius Husky (3,937 vertices, 49 bones) walks by its own Walk action plus a forward
travel of 2 % of its length per frame; each frame's subject mask is its silhouette rasterized at
854x480 through a fixed side-on camera. The tracker starts from the true first pose. Prints the
frame rate in wall-clock and CPU time, where the time goes (counts per frame, cost of one outline
refresh, of one bone's error evaluation and of one batch of Algorithm 1, cProfile's top
functions) and the accuracy (silhouette IoU, in-plane joint-angle error), next to simply holding
the first pose.

    .venv/bin/python -m bench.tracker_speed [--frames 36] [--profile] [--setting name=value ...]
"""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import ast
import cProfile
import pstats
import sys
import time
from pathlib import Path

import cv2
import numpy as np

DATA = Path(__file__).resolve().parent.parent.parent / "shared" / "data"


def scene(frames):
    import bpy

    from .husky_walk import read_husky_walk, side_on_clip

    bpy.ops.wm.read_factory_settings(use_empty=True)
    model, subject, camera, truth, masks = side_on_clip(read_husky_walk(DATA), frames)
    return model, subject, camera.projection, truth, masks


def accuracy(model, subject, truth, bases):
    from .husky_walk import angle_errors_deg

    return float(np.mean(angle_errors_deg(model, subject, bases, truth)))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=36)
    parser.add_argument("--profile", action="store_true", help="print cProfile's top functions")
    parser.add_argument("--setting", action="append", default=[], help="a TrackerSettings field, name=value")
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    from contour_mocap.core.metrics import silhouette_iou
    from contour_mocap.core.paper_tracker import TrackerSettings, _FrameFit, start_tracking, track_sequence

    overrides = {}
    for item in args.setting:
        name, value = item.split("=", 1)
        overrides[name] = ast.literal_eval(value) if value[:1] not in "'\"" and not value.isalpha() else value.strip("'\"")
    settings = TrackerSettings(**overrides)
    model, subject, P, truth, masks = scene(args.frames)
    print(f"model: {len(model.rest_vertices)} vertices, {len(model.triangles)} triangles, {len(model.skeleton)} bones; "
          f"{args.frames} frames at {masks[0].shape[1]}x{masks[0].shape[0]}; settings {settings}")

    # the cost of the two building blocks
    state = start_tracking(model, truth[0], masks[0], P, subject.matrix, settings)
    fit = _FrameFit(model, truth[0], state.errors, masks[1], P, subject.matrix, settings)
    repeats = 20
    started = time.perf_counter()
    for _ in range(repeats):
        fit.refresh()
    refresh_ms = (time.perf_counter() - started) / repeats * 1e3
    leg = model.skeleton.names.index("FrontUpperLeg.L")
    started = time.perf_counter()
    for _ in range(200):
        fit.evaluate(fit.points_of(leg))
    evaluate_ms = (time.perf_counter() - started) / 200 * 1e3
    started = time.perf_counter()
    for _ in range(200):
        fit.prepared.clear()
        fit.prepare([leg])
    prepare_ms = (time.perf_counter() - started) / 200 * 1e3
    print(f"one outline refresh {refresh_ms:.2f} ms ({len(fit.point_bone)} contour points); "
          f"one bone's E_p/E_n ({fit.starts[leg + 1] - fit.starts[leg]} points) {evaluate_ms:.3f} ms; "
          f"its E and one step either way (one batch) {prepare_ms:.3f} ms")

    profiler = cProfile.Profile() if args.profile else None
    if profiler:
        profiler.enable()
    started, cpu = time.perf_counter(), time.process_time()
    results = track_sequence(model, truth[0], masks, [P] * args.frames, subject.matrix, settings)
    wall, cpu = time.perf_counter() - started, time.process_time() - cpu
    if profiler:
        profiler.disable()
    tracked = args.frames - 1
    counts = {key: np.mean([r.counts[key] for r in results[1:]]) for key in results[1].counts}
    print(f"tracking: {tracked / wall:.2f} frames/s wall, {tracked / cpu:.2f} frames/s CPU "
          f"({wall / tracked * 1e3:.0f} ms per frame); per frame: "
          + ", ".join(f"{key} {value:.0f}" for key, value in counts.items()))
    iou = np.array([r.fit_score for r in results[1:]])
    held_iou = np.array([silhouette_iou(masks[0], m) for m in masks[1:]])
    print(f"silhouette IoU: mean {iou.mean():.3f}, min {iou.min():.3f} (holding the first pose: {held_iou.mean():.3f})")
    print(f"in-plane joint-angle error: {accuracy(model, subject, truth[1:], [r.basis for r in results[1:]]):.2f} deg "
          f"(holding the first pose: {accuracy(model, subject, truth[1:], [truth[0]] * tracked):.2f} deg)")
    if profiler:
        pstats.Stats(profiler).sort_stats("tottime").print_stats(14)
    return 0


if __name__ == "__main__":
    sys.exit(main())
