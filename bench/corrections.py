"""What the artist's corrections buy: the whole pipeline, then joint pins on a few frames, as
the user guide describes (a clip track named after a bone pulls that joint to its marker on
every frame it has one), and one of the artist's two ways on from there.

    .venv/bin/python -m bench.corrections --dataset davis:dog --budget 2 4 8 --out bench_out/corrections_dog.json
        [--joints paws|legs|all] [--choose even|flagged] [--fix retrack|refit]

The artist is simulated from the dataset's annotated joints: on each corrected frame a marker
on every annotated joint of the chosen kind (`paws`: each leg's lowest scored joint, four
clicks a frame; `legs`: every scored leg joint; `all`: every scored joint). Then
- `--fix retrack`: Track Forward again from the fit frame, the pins in place;
- `--fix refit`: Fit Initial Pose on each corrected frame from its tracked pose with the pins
  (bone scales kept; it keys the pose as the artist's), then Propagate Correction from each.
Which frames:
- `even`: `budget` annotated frames spread evenly over the tracked range (one row per budget,
  each from the uncorrected run's saved scene);
- `flagged`: the artist's loop with the check markers: correct the first flagged annotated
  frame not corrected yet, repeat (one row per round, up to the largest budget; it stops early
  when no annotated frame is flagged).
Each row scores PCK over every tracked annotated frame, and over the frames not corrected (what
the corrections carried to the frames around them).
"""

import argparse
import json
import sys
import time
from pathlib import Path

import bpy

from contour_mocap.core.components import LEGS
from contour_mocap.core.errors import InputError

from . import datasets
from .datasets.joint_targets import joint_targets, scored_joints
from .run import (DEFAULT_CACHE, DEFAULT_DATA_ROOT, exit_status, load_pipeline, mask_scores, pck_scores,
                  resolved_reference)


def pin_targets(targets, scored, model, kind):
    """The joint targets an artist pins on a corrected frame: per leg its lowest scored joint
    (`paws`), every scored leg joint (`legs`), or every scored joint (`all`)."""
    if kind == "all":
        return {name: target for name, target in targets.items() if name in scored}
    skeleton = model.skeleton
    chosen = {}
    for leg in LEGS:
        in_leg = [(model.depth[skeleton.index(bone)], end == "tail", name)
                  for name, (bone, end) in targets.items()
                  if name in scored and model.components[skeleton.index(bone)] == leg]
        if in_leg:
            picked = [max(in_leg)] if kind == "paws" else in_leg
            chosen.update({name: targets[name] for _, _, name in picked})
    if not chosen:
        raise InputError("the reference model has no scored leg joints to pin")
    return chosen


def evenly(frames, count):
    """`count` of `frames` (sorted) spread evenly: the middles of `count` equal stretches."""
    if count >= len(frames):
        return list(frames)
    return [frames[int((i + 0.5) * len(frames) / count)] for i in range(count)]


class Corrections:
    """The scene the pipeline saved, reopened for each set of corrections: pins added, then
    Track Forward again (`retrack`) or each corrected frame refitted and propagated (`refit`)."""

    def __init__(self, dataset, reference, result, options):
        self.dataset, self.reference, self.options = dataset, reference, options
        self.blend, self.count, self.solver = result["blend"], len(result["frames"]), result["solver"]
        self.initial = dataset.initial_frame
        self.targets = {name: tuple(value) for name, value in options["joint_targets"].items()}
        visible = dataset.joints_2d()[1]
        self.annotated = [f for f in range(self.initial + 1, self.count) if visible[f].any()]
        self._attach()
        self.pinned_targets = pin_targets(self.targets, set(scored_joints(dataset, reference)), self.capture.model,
                                          options["joints"])

    def _attach(self):
        from contour_mocap.operators import capture as capture_module

        self.context = bpy.context
        self.scene = self.context.scene
        self.capture = capture_module.gather(self.context)

    def reset(self):
        """Back to the uncorrected run: its saved scene reopened."""
        bpy.ops.wm.open_mainfile(filepath=self.blend)
        self._attach()

    def pin(self, frames):
        from .pipeline import pin_annotated

        pin_annotated(self.capture.clip, self.dataset, frames, self.pinned_targets)

    def retrack(self, frames):
        """Track Forward again from the fit, the pins on `frames` in place."""
        from .pipeline import track_forward

        return track_forward(self.scene, self.initial, self.count, self.solver, self.options["motion"])

    def refit(self, frames):
        """The artist's other way: on each corrected frame Fit Initial Pose from the tracked pose
        with the pins (bone scales kept), which keys it as the artist's, then Propagate
        Correction from each, forward and backward up to the neighbouring keys."""
        from contour_mocap.commands.blend_session import run_operator

        started = time.perf_counter()
        self.context.view_layer.objects.active = self.capture.armature
        for f in sorted(frames):
            self.scene.frame_set(f + 1)
            run_operator(bpy.ops.contour_mocap.fit_initial_pose, fit_bone_scales=False)
        for f in sorted(frames):
            self.scene.frame_set(f + 1)
            run_operator(bpy.ops.contour_mocap.propagate_correction, solver=self.solver, **self.options["motion"])
        return time.perf_counter() - started

    def flagged(self):
        from contour_mocap.operators.tracking import flagged_frames

        return [frame - 1 for frame in flagged_frames(self.scene)]

    def row(self, pinned, seconds):
        from .pipeline import read_back

        result = read_back(self.context, self.count, self.initial, self.targets)
        later = [k for k in range(self.count) if k > self.initial]
        free = [k for k in later if k not in set(pinned)]
        all_01, all_02, joints = pck_scores(self.dataset, result, later, self.reference)
        free_01, free_02, free_joints = pck_scores(self.dataset, result, free, self.reference)
        flagged = self.flagged()
        row = {"pinned": sorted(int(f) for f in pinned), "pck_0.1": all_01, "pck_0.2": all_02, "pck_joints": joints,
               "pck_0.1_unpinned": free_01, "pck_0.2_unpinned": free_02, "pck_joints_unpinned": free_joints,
               "silhouette_iou_mean": mask_scores(self.dataset, result, later)[1],
               "flagged": len(flagged), "flagged_annotated": sorted(set(flagged) & set(self.annotated)),
               "seconds": seconds}
        print(json.dumps(row), flush=True)
        return row


def run(args):
    dataset = datasets.build(args.dataset, args.cache, args.data_root, None)
    reference = resolved_reference(dataset, args.reference, args.data_root)
    pipeline = load_pipeline()
    options = {"joint_targets": joint_targets(dataset, reference), "frames": None, "data_root": str(args.data_root),
               "solver": args.solver, "motion": {"turns": True, "depth": True}, "joints": args.joints}
    result = pipeline.run(dataset.root, reference, options)
    session = Corrections(dataset, reference, result, options)
    correct = session.retrack if args.fix == "retrack" else session.refit
    rows = [session.row([], result["timings"]["tracking_seconds"])]
    if args.choose == "even":
        for budget in args.budget:
            session.reset()
            pinned = evenly(session.annotated, budget)
            session.pin(pinned)
            rows.append(session.row(pinned, correct(pinned)))
    else:
        pinned = []
        for _ in range(max(args.budget)):
            candidates = [f for f in session.flagged() if f in session.annotated and f not in pinned]
            if not candidates:
                break
            pinned.append(candidates[0])
            session.pin(pinned[-1:])
            rows.append(session.row(pinned, correct(pinned[-1:])))
    report = {"dataset": dataset.name, "reference": reference, "joints": args.joints, "fix": args.fix,
              "pinned_joints": list(session.pinned_targets), "choose": args.choose,
              "annotated_frames": session.annotated, "rows": rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1) + "\n")
    return 0


def main(argv=None):
    parser = argparse.ArgumentParser(prog="bench.corrections", description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", required=True, help="davis:<sequence>, gltf:<file.glb>:<action> or demo")
    parser.add_argument("--out", required=True, type=Path, help="JSON file for the rows")
    parser.add_argument("--budget", type=int, nargs="+", default=[1, 2, 4], help="how many frames are corrected")
    parser.add_argument("--joints", choices=("paws", "legs", "all"), default="paws", help="which joints the artist pins")
    parser.add_argument("--fix", choices=("retrack", "refit"), default="retrack",
                        help="Track Forward again with the pins, or Fit Initial Pose on each corrected frame "
                             "and Propagate Correction from it")
    parser.add_argument("--choose", choices=("even", "flagged"), default="even", help="which frames are corrected")
    parser.add_argument("--reference", help="default_dog or a .glb/.fbx rig (default: the dataset's own rig)")
    parser.add_argument("--solver", help="tracker to run (default: the pipeline's own)")
    parser.add_argument("--data-root", type=Path, default=DEFAULT_DATA_ROOT)
    parser.add_argument("--cache", type=Path, default=DEFAULT_CACHE)
    return exit_status(run, parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
