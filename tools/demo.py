"""`make demo`: the main job on the project's own sample, start to finish.

Renders the default dog walking and then sitting, filmed by a moving camera over a textured
ground; then, as an artist would in Blender: segment the dog from a first-frame mask, solve the
camera with Blender's tracker leaving the dog's tracks out (`--camera known` keys the camera the
footage was filmed with instead, as imported tracks or a fixed camera give it), fit the initial pose, track forward to the end. Writes demo_out/demo.blend (footage, solved
camera, keyed rig), demo_out/overlay.mp4 (model contour and skeleton over the footage, the
segmented subject's contour in another colour), demo_out/contact_sheet.png, and a metrics table
against the known motion (demo_out/metrics.json and printed).

    .venv/bin/python tools/demo.py [--frames N] [--size WxH] [--out DIR] [--camera known|solve]
"""

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import bpy  # noqa: F401  (the bpy module loads before the extension)
import cv2
import numpy as np

import contour_mocap
from contour_mocap.bench import datasets, pipeline
from contour_mocap.bench.datasets.joint_targets import joint_targets
from contour_mocap.bench.run import score
from contour_mocap.core.errors import ContourMocapError

REPO = Path(__file__).resolve().parent.parent
MODEL_COLOUR = (60, 220, 60)      # BGR: the model's projected contour and skeleton
SUBJECT_COLOUR = (40, 120, 255)   # the segmented subject's contour


def stage(message):
    print(f"[demo {time.strftime('%H:%M:%S')}] {message}", flush=True)


def _outline(image, mask, colour, thickness):
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(image, contours, -1, colour, thickness, cv2.LINE_AA)


def overlay_frame(image, subject_mask, model_mask, bones):
    """One overlay frame: subject contour, model contour, skeleton lines and joints."""
    frame = image.copy()
    scale = max(1, round(frame.shape[0] / 240))
    if subject_mask is not None:
        _outline(frame, subject_mask, SUBJECT_COLOUR, scale)
    if model_mask is not None:
        _outline(frame, model_mask, MODEL_COLOUR, scale)
    for head, tail in bones:
        if np.isfinite(head).all() and np.isfinite(tail).all():
            a, b = tuple(np.round(head).astype(int)), tuple(np.round(tail).astype(int))
            cv2.line(frame, a, b, (255, 255, 255), scale + 1, cv2.LINE_AA)
            cv2.line(frame, a, b, MODEL_COLOUR, scale, cv2.LINE_AA)
            cv2.circle(frame, a, scale + 1, (0, 0, 0), -1, cv2.LINE_AA)
    return frame


def write_overlay(dataset, result, out_dir, fps):
    frames = []
    for k, index in enumerate(result["frames"]):
        frames.append(overlay_frame(dataset.read_image(index), result["segmentation_masks"][k],
                                    result["model_masks"][k], result["skeleton_2d"][k]))
    height, width = frames[0].shape[:2]
    video = out_dir / "overlay.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
    for frame in frames:
        writer.write(frame)
    writer.release()
    return video, frames


def contact_sheet(frames, path, columns=3, rows=2):
    picks = np.linspace(0, len(frames) - 1, columns * rows).round().astype(int)
    tiles = [frames[i] for i in picks]
    sheet = np.vstack([np.hstack(tiles[r * columns:(r + 1) * columns]) for r in range(rows)])
    cv2.imwrite(str(path), sheet)
    return path


def metrics_table(report):
    rows = [("segmentation J (mean IoU)", report["segmentation"]["iou_mean"]),
            ("tracking silhouette IoU", report["tracking"]["silhouette_iou_mean"]),
            ("PCK@0.1", report["tracking"]["pck_0.1"]), ("PCK@0.2", report["tracking"]["pck_0.2"]),
            ("in-plane angle error (deg)", report["tracking"]["angle_error_deg"]),
            ("segmentation fps", report["segmentation"]["fps"]), ("tracking fps", report["tracking"]["fps"])]
    return "\n".join(f"  {name:<28} {'-' if value is None else f'{value:.3f}'}" for name, value in rows)


def main(argv=None):
    parser = argparse.ArgumentParser(description="Run Contour Mocap end to end on its own sample footage.")
    parser.add_argument("--frames", type=int, default=None, help="footage length (default: the full walk and sit)")
    parser.add_argument("--size", default="854x480", help="footage size WxH")
    parser.add_argument("--out", type=Path, default=REPO / "demo_out")
    parser.add_argument("--camera", choices=("known", "solve"), default="solve",
                        help="solved with Blender's tracker, the segmented dog left out (default), or the camera "
                             "the footage was filmed with, keyed as an imported camera")
    parser.add_argument("--solver", default=None, help="tracker (default: the pipeline's first)")
    args = parser.parse_args(argv)
    width, height = (int(v) for v in args.size.lower().split("x"))
    contour_mocap.register()
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    try:
        stage(f"rendering the sample footage ({width}x{height})")
        dataset = datasets.build("demo", out / "dataset_cache", REPO.parent / "shared" / "data",
                                 args.frames, (width, height))
        stage(f"{len(dataset)} frames; setting up the camera, segmenting, fitting and tracking")
        work = out / "work"
        options = {"joint_targets": joint_targets(dataset, "default_dog"), "frames": None,
                   "camera": args.camera, "work_dir": work, "solver": args.solver}
        result = pipeline.run(dataset.root, "default_dog", options)
        shutil.copyfile(result["blend"], out / "demo.blend")
        masks = Path(result["blend"]).with_name("scene_masks")
        if masks.is_dir():
            shutil.copytree(masks, out / "demo_masks", dirs_exist_ok=True)
        report = {"dataset": dataset.name, "frames": len(result["frames"]), **score(dataset, result, "default_dog"),
                  "total_seconds": time.perf_counter() - started}
        stage("writing the overlay video and the contact sheet")
        video, frames = write_overlay(dataset, result, out, dataset.meta.get("fps", 24))
        sheet = contact_sheet(frames, out / "contact_sheet.png")
        (out / "metrics.json").write_text(json.dumps(report, indent=1) + "\n")
    except ContourMocapError as error:
        print(f"demo: error: {error}", file=sys.stderr)
        return 1
    stage("done")
    print(f"\nMetrics against the known motion ({report['frames']} frames):\n{metrics_table(report)}")
    print(f"\nWrote {out / 'demo.blend'}\n      {video}\n      {sheet}\n      {out / 'metrics.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
