"""One benchmark run: build (or reuse) a dataset, run the whole pipeline on it, score it.

    .venv/bin/python -m bench.run --dataset davis:dog --out bench_out/davis_dog.json
    tools/contour-mocap bench --dataset gltf:Fox.glb:Walk --out fox.json --frames 24

The pipeline is `bench.pipeline.run(dataset_dir, reference, options) -> dict`; its return shape
and the scores' definitions are in docs/benchmarks.md. Datasets are cached under
bench_out/datasets/ so renders happen once.
"""

import argparse
import importlib
import json
import resource
import sys
import time
from pathlib import Path

import numpy as np

from contour_mocap.core import metrics
from contour_mocap.core.errors import InputError
from contour_mocap.core.segment import REFINE_CUTS
from contour_mocap.core.silhouette_tracker import SilhouetteTrackerSettings

from . import datasets, setting_overrides
from .datasets.joint_targets import joint_targets, rig_key, scored_joints

REPO = Path(__file__).resolve().parent.parent
DEFAULT_DATA_ROOT = REPO.parent / "shared" / "data"
DEFAULT_CACHE = REPO / "bench_out" / "datasets"


def add_arguments(parser):
    parser.add_argument("--dataset", required=True, help="davis:<sequence>, gltf:<file.glb>:<action> or demo")
    parser.add_argument("--out", required=True, type=Path, help="JSON file for the scores")
    parser.add_argument("--reference", help="default_dog or a .glb/.fbx rig (default: the dataset's own rig)")
    parser.add_argument("--data-root", type=Path, default=DEFAULT_DATA_ROOT,
                        help="folder holding davis2016_480p/ and badja_joint_annotations/")
    parser.add_argument("--frames", type=int, help="frames to render / track (default: the whole dataset)")
    parser.add_argument("--cache", type=Path, default=DEFAULT_CACHE, help="where built datasets are kept")
    parser.add_argument("--solver", help="tracker to run, one of bench.pipeline.SOLVERS (default: the pipeline's own)")
    parser.add_argument("--no-turns", dest="turns", action="store_false",
                        help="Track Forward without the Turns option (silhouette tracker)")
    parser.add_argument("--no-depth", dest="depth", action="store_false",
                        help="Track Forward without the Nearer / Farther option (silhouette tracker)")
    parser.add_argument("--seg-scale", type=float, default=None,
                        help="Segment Subject's Working Scale (default: the operator's own)")
    parser.add_argument("--seg-seed", type=int, default=None,
                        help="Segment Subject's Seed (default: the operator's own); runs with other seeds show "
                             "how far a row's scores move by chance")
    parser.add_argument("--seg-band", type=float, default=None,
                        help="Segment Subject's Edge Band, frame px (default: the operator's own)")
    parser.add_argument("--seg-edge-cut", choices=REFINE_CUTS, default=None,
                        help="Segment Subject's Edge Cut (default: the operator's own)")
    parser.add_argument("--setting", action="append", default=[], metavar="NAME=VALUE",
                        help="override a silhouette tracker setting for Track Forward (repeatable), e.g. "
                             "reach_share=0.005")
    parser.add_argument("--true-masks", action="store_true",
                        help="fit and track on the dataset's ground-truth masks instead of the segmentation's "
                             "(what the masks cost the tracker)")


def default_reference(dataset):
    own = dataset.meta["reference"]
    return own["path"] if own["kind"] == "gltf" else "default_dog"


def resolved_reference(dataset, reference, data_root):
    """The reference model to fit: `reference` (or the dataset's own), a rig as its full path."""
    reference = reference or default_reference(dataset)
    if reference != "default_dog":
        reference = str(datasets.resolve_rig(reference, data_root).resolve())
    return reference


def load_pipeline():
    try:
        return importlib.import_module("contour_mocap.bench.pipeline")
    except ModuleNotFoundError as error:
        if error.name != "contour_mocap.bench.pipeline":
            raise
        raise InputError("bench/pipeline.py is missing: the pipeline runner (Fit Initial Pose + Track Forward) "
                         "is not written yet, so only the dataset could be built") from None


def mean(values):
    values = [v for v in values if v is not None and not np.isnan(v)]
    return float(np.mean(values)) if values else None


def rate(count, seconds):
    return float(count / seconds) if seconds and seconds > 0 else None


def number(value):
    return None if value is None or np.isnan(value) else float(value)


def mask_scores(dataset, result, later):
    """Mean segmentation J over the frames that were not segmentation keys, and mean model
    silhouette IoU over the frames after the initial fit (a missing model mask scores 0)."""
    indices = result["frames"]
    keys = set(result.get("segmentation_keys", [dataset.initial_frame]))
    after = set(later)
    seg, model = [], []
    for k, index in enumerate(indices):
        if index in keys and k not in after:
            continue
        truth = dataset.read_mask(index)
        if index not in keys and result["segmentation_masks"][k] is not None:
            seg.append(metrics.silhouette_iou(result["segmentation_masks"][k], truth))
        if k in after:
            mask = result["model_masks"][k]
            model.append(0.0 if mask is None else metrics.silhouette_iou(mask, truth))
    return mean(seg), mean(model)


def pck_scores(dataset, result, later, reference):
    """PCK@0.1, PCK@0.2 and the number of joints counted, over the frames after the initial fit
    and the joints scored for this reference (joint_targets.scored_joints)."""
    names = dataset.joint_names
    predicted = np.full((len(result["frames"]), len(names), 2), np.nan)
    for j, name in enumerate(names):
        if name in result["joints_2d"]:
            predicted[:, j] = np.asarray(result["joints_2d"][name], float).reshape(-1, 2)
    rows = np.array([result["frames"][k] for k in later], int)
    pixels, visible = dataset.joints_2d()
    scored = np.isin(names, scored_joints(dataset, reference))
    truth, vis = pixels[rows], visible[rows] & scored
    scales = np.array([metrics.pck_scale(dataset.read_mask(i)) for i in rows])
    guess = predicted[later] if later else np.zeros((0, len(names), 2))
    return (number(metrics.pck(guess, truth, vis, scales, 0.1)), number(metrics.pck(guess, truth, vis, scales, 0.2)),
            int(np.count_nonzero(metrics.pck_candidates(truth, vis))))


def angle_score(dataset, result, later, reference):
    """Mean in-plane angle error (degrees) after the initial fit; None unless the dataset has
    angles and is tracked with its own rig."""
    truth_angles = dataset.angles()
    if truth_angles is None or rig_key(reference) != rig_key(default_reference(dataset)):
        return None
    bones, values = truth_angles
    guess = np.full((len(later), len(bones)), np.nan)
    for b, bone in enumerate(bones):
        if bone in result.get("angles", {}):
            guess[:, b] = np.asarray(result["angles"][bone], float)[later]
    rows = [result["frames"][k] for k in later]
    return number(metrics.mean_angle_error_deg(guess, values[rows]))


def score(dataset, result, reference):
    """The JSON fields of issue 7 from a pipeline result (docs/benchmarks.md)."""
    result = {**result, "frames": [int(i) for i in result["frames"]]}
    later = [k for k, i in enumerate(result["frames"]) if i > dataset.initial_frame]
    seg_iou, model_iou = mask_scores(dataset, result, later)
    pck_01, pck_02, counted = pck_scores(dataset, result, later, reference)
    timings = result.get("timings", {})
    return {
        "segmentation": {"iou_mean": seg_iou,
                         "fps": rate(len(result["frames"]), timings.get("segmentation_seconds"))},
        "tracking": {"silhouette_iou_mean": model_iou, "pck_0.1": pck_01, "pck_0.2": pck_02,
                     "pck_joints": counted, "angle_error_deg": angle_score(dataset, result, later, reference),
                     "fps": rate(len(later), timings.get("tracking_seconds"))},
        "timings": {k: float(v) for k, v in timings.items()},
    }


def peak_rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run(args):
    started = time.perf_counter()
    dataset = datasets.build(args.dataset, args.cache, args.data_root, args.frames)
    built = time.perf_counter()
    reference = resolved_reference(dataset, args.reference, args.data_root)
    unknown = setting_overrides.unknown([SilhouetteTrackerSettings], args.setting)
    if unknown:
        raise InputError(f"the silhouette tracker has no setting {', '.join(unknown)}")
    settings = setting_overrides.parsed(SilhouetteTrackerSettings, args.setting)
    pipeline = load_pipeline()
    options = {"joint_targets": joint_targets(dataset, reference), "frames": args.frames,
               "data_root": str(args.data_root), "solver": args.solver,
               "motion": {"turns": args.turns, "depth": args.depth}, "seg_scale": args.seg_scale,
               "seg_seed": args.seg_seed, "seg_band": args.seg_band, "seg_edge_cut": args.seg_edge_cut,
               "true_masks": args.true_masks, "tracker_settings": settings}
    result = pipeline.run(dataset.root, reference, options)
    finished = time.perf_counter()
    report = {"dataset": dataset.name, "reference": reference, "solver": args.solver, "motion": options["motion"],
              "seg_scale": args.seg_scale, "seg_seed": args.seg_seed, "seg_band": args.seg_band,
              "seg_edge_cut": args.seg_edge_cut, "true_masks": args.true_masks, "tracker_settings": settings,
              "frames": len(result["frames"]),
              **score(dataset, result, reference),
              "total_seconds": finished - built, "dataset_seconds": built - started,
              "peak_rss_mb": peak_rss_mb()}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1) + "\n")
    print(json.dumps(report))
    return 0


def exit_status(run, args):
    """run(args)'s status; bad input is one line on stderr naming what is wrong, and status 1."""
    try:
        return run(args)
    except InputError as error:
        print(f"bench: error: {error}", file=sys.stderr)
        return 1


def main(argv=None):
    parser = argparse.ArgumentParser(prog="bench.run", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return exit_status(run, parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
