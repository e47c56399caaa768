"""Long footage: a generated 854x480 video (default 10,000 frames) through segmentation and the
tracker, printing time per frame over the run (first / last stretch) and memory (RSS samples and
the peak; the target is under 1.5 GB).

The subject is the default dog's silhouette (the tracker's own reference model, rasterized by
core.fit.silhouette_of from a side camera) walking back and forth over a textured background, with
a bob and a slight change of scale, written with cv2.VideoWriter (mp4v: a few MB per thousand
frames) into a temporary folder, which is deleted afterwards. Segmentation (core SegmentRun, as the
operator and the command drive it) starts from the true mask of frame 0 and writes its PNG cache
(its first pass, reading the clip for the background plate, is timed apart from the frames);
the tracker (core TrackRun, masks read back from that cache) runs on a stretch at the start and
one at the end, since it takes far longer per frame than segmentation.

    python -m bench.long_footage [--frames 10000] [--track-frames 150]
"""

import argparse
import json
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from contour_mocap.core.fit import silhouette_of
from contour_mocap.core.frames import FrameSource
from contour_mocap.core.segment import SegmentSettings
from contour_mocap.core.segment_cache import MaskCache
from contour_mocap.core.segment_run import SegmentRun
from contour_mocap.core.skeleton import forward_kinematics
from contour_mocap.core.track_run import TrackRun

SIZE = (854, 480)
SUBJECT_FRAME = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])


def rss_mb():
    """Current resident set size in MB (Linux /proc)."""
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * resource.getpagesize() / 2 ** 20


def peak_rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def default_dog_model():
    """The default dog as the tracker's model (built through the extension in headless Blender)."""
    import bpy
    import contour_mocap
    from contour_mocap.core.tracker_model import build_tracker_model
    from contour_mocap.operators import rig_bridge

    bpy.ops.wm.read_factory_settings(use_empty=True)
    if not hasattr(bpy.types, "CONTOUR_MOCAP_OT_add_default_dog"):
        contour_mocap.register()
    bpy.ops.contour_mocap.add_default_dog()
    armature = bpy.context.active_object
    reference = rig_bridge.reference_from_armature(armature)
    return build_tracker_model(reference.skeleton, reference.vertices, reference.skin, reference.triangles,
                               armature_matrix=np.array(armature.matrix_world), components=reference.components)


def side_projection(model, width, height, focal=830.0, span=0.35):
    """A camera on the subject frame's -y side (looking along +y), the dog spanning `span` of the width."""
    from contour_mocap.core.camera import FrameCamera, Intrinsics

    world = forward_kinematics(model.skeleton, np.tile(np.eye(4), (len(model.skeleton.names), 1, 1)),
                               root=model.armature_matrix)
    centre = world[:, :3, 3].mean(axis=0)
    size = np.ptp(model.rest_vertices, axis=0).max()
    camera = np.eye(4)
    camera[:3, :3] = [[1, 0, 0], [0, 0, 1], [0, -1, 0]]       # x right, y up (world z), looking along +y
    camera[:3, 3] = centre + np.array([0.0, -focal * size / (span * width), 0.0])
    return FrameCamera(Intrinsics(width, height, focal, width / 2, height / 2), camera).projection


def subject_mask(base, frame, count, width, height):
    """The silhouette moved along a back-and-forth walk with a bob and a slow change of scale."""
    phase = 2 * np.pi * frame / min(count, 400)
    dx = 0.3 * width * np.sin(phase)
    dy = 6.0 * np.sin(8 * phase)
    scale = 1.0 + 0.08 * np.sin(phase / 3)
    centre = (width / 2, height / 2)
    warp = cv2.getRotationMatrix2D(centre, 0.0, scale)
    warp[:, 2] += (dx, dy)
    return cv2.warpAffine(base.astype(np.uint8), warp, (width, height), flags=cv2.INTER_NEAREST) > 0


def write_video(path, model, P, count, width, height):
    """The footage, one frame at a time (nothing held but the current frame)."""
    world = forward_kinematics(model.skeleton, np.tile(np.eye(4), (len(model.skeleton.names), 1, 1)),
                               root=model.armature_matrix)
    base = silhouette_of(model, world, P, (height, width))
    rng = np.random.default_rng(3)
    background = cv2.GaussianBlur(rng.integers(0, 255, (height, width, 3), dtype=np.uint8), (0, 0), 9)
    background = cv2.normalize(background, None, 60, 200, cv2.NORM_MINMAX)
    fur = np.clip(np.array([40, 90, 150]) + cv2.GaussianBlur(rng.normal(0, 40, (height, width, 1)), (0, 0), 2)[..., None],
                  0, 255).astype(np.uint8)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 24, (width, height))
    try:
        for frame in range(count):
            mask = subject_mask(base, frame, count, width, height)
            image = background.copy()
            image[mask] = fur.reshape(height, width, 3)[mask]
            writer.write(image)
            if frame == 0:
                first = mask
    finally:
        writer.release()
    return base, first


def stretch(times, n):
    return {"first_ms": round(1000 * float(np.mean(times[:n])), 1), "last_ms": round(1000 * float(np.mean(times[-n:])), 1)}


def run(frames=10000, track_frames=150, size=SIZE, folder=None, log=print):
    """Generate, segment and track; returns the figures (also printed through `log`)."""
    width, height = size
    own = folder is None
    folder = Path(tempfile.mkdtemp(prefix="long_footage_")) if own else Path(folder)
    try:
        model = default_dog_model()
        P = side_projection(model, width, height)
        began = time.perf_counter()
        video = folder / "footage.mp4"
        _, first = write_video(video, model, P, frames, width, height)
        log(f"wrote {frames} frames {width}x{height} in {time.perf_counter() - began:.0f} s, "
            f"{video.stat().st_size / 2 ** 20:.1f} MB")

        source = FrameSource(video)
        cache = MaskCache(folder / "masks")
        run_ = SegmentRun(source, cache, {0: first}, 0, len(source) - 1, SegmentSettings())
        began = time.perf_counter()
        while run_.reading_background:  # the first pass: the clip's background plate
            run_.step()
        background_seconds = time.perf_counter() - began
        log(f"read the background of {run_.background_read} frames in {background_seconds:.1f} s")
        times, rss = [], {}
        every = max(len(source) // 10, 1)
        while True:
            started = time.perf_counter()
            if not run_.step():
                break
            times.append(time.perf_counter() - started)
            if len(times) % every == 0:
                rss[len(times)] = round(rss_mb())
                log(f"  segmented {len(times)} frames, {1000 * np.mean(times[-every:]):.1f} ms/frame, RSS {rss[len(times)]} MB")
        run_.finish()
        n = min(1000, max(len(times) // 4, 1))
        figures = {"frames": frames, "size": [width, height], "segment": {**stretch(times, n), "stretch": n,
                   "mean_ms": round(1000 * float(np.mean(times)), 1), "rss_mb": rss, "flagged": len(run_.flagged),
                   "background_seconds": round(background_seconds, 1)}}
        log(f"segment: {json.dumps(figures['segment'])}")

        if track_frames:
            shape = (height, width)
            names = source.names
            track = {}
            cycle = 3 * min(frames, 400)   # the walk, bob and scale are all back where frame 0 had them
            end_start = (max(len(names) - track_frames - 1, 0) // cycle) * cycle
            for label, start in (("start", 0), ("end", end_start)):
                rest = np.tile(np.eye(4), (len(model.skeleton.names), 1, 1))
                tracker = TrackRun(model, start, rest, range(start + 1, min(start + 1 + track_frames, len(names))),
                                   lambda f: cache.read(names[f], shape), lambda f: P, SUBJECT_FRAME)
                seconds = []
                while not tracker.finished:
                    began = time.perf_counter()
                    tracker.step()
                    seconds.append(time.perf_counter() - began)
                track[label] = {"from_frame": start, "frames": len(seconds), "ms_per_frame": round(1000 * float(np.mean(seconds)), 1),
                                "mean_iou": round(float(np.mean([t.fit_score for t in tracker.done])), 3),
                                "rss_mb": round(rss_mb())}
                log(f"track {label}: {json.dumps(track[label])}")
            figures["track"] = track
        figures["peak_rss_mb"] = round(peak_rss_mb())
        log(f"peak RSS {figures['peak_rss_mb']} MB (target < 1536 MB)")
        return figures
    finally:
        if own:
            shutil.rmtree(folder, ignore_errors=True)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=10000)
    parser.add_argument("--track-frames", type=int, default=150, help="frames tracked at the start and at the end")
    args = parser.parse_args(argv)
    figures = run(args.frames, args.track_frames, log=lambda line: print(line, flush=True))
    print(json.dumps(figures))
    return 0 if figures["peak_rss_mb"] < 1536 else 1


if __name__ == "__main__":
    sys.exit(main())
