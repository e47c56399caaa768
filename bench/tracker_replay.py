"""Record the silhouette tracker's calls on a pipeline run; replay them against another checkout.

    .venv/bin/python -m bench.tracker_replay record --dataset davis:dog --out bench_out/replay/davis_dog.pkl
    .venv/bin/python -m bench.tracker_replay compare bench_out/replay/davis_dog.pkl --other /path/to/checkout

Each frame of a track starts from the last, so a whole run's time moves with the machine's
load and its scores are a weak test of "the same fit". A recording holds every `track_frame`
call of a pipeline run (model, state handed in, mask, camera, settings, pose returned);
`compare` runs this checkout's tracker and the other checkout's on each call from its recorded
state, the two in turns in one process (load changes hit both alike), and prints their CPU
time and the largest difference of their poses (0: the same fit).
"""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import dataclasses
import importlib
import inspect
import json
import pickle
import sys
import time
import types
from pathlib import Path

import numpy as np

from contour_mocap.core import silhouette_tracker

from . import datasets, pipeline
from .datasets.joint_targets import joint_targets
from .run import DEFAULT_CACHE, DEFAULT_DATA_ROOT, resolved_reference


def recorder(track_frame, calls):
    """`track_frame` wrapped to append each call's inputs and returned pose to `calls`. The
    arguments are bound against its own signature, so a parameter added there (the second
    process's `helper`) passes through."""
    signature = inspect.signature(track_frame)

    def recording(*args, **kwargs):
        call = signature.bind(*args, **kwargs)
        call.apply_defaults()
        result = track_frame(*args, **kwargs)
        calls.append({name: call.arguments[name] for name in ("model", "previous", "mask", "P", "subject_frame",
                                                                "settings", "pins")} | {"basis": result.basis})
        return result
    return recording


def record(dataset, out):
    """Run the pipeline on `dataset` with the silhouette tracker and pickle its calls to `out`."""
    calls = []
    original = silhouette_tracker.track_frame

    import contour_mocap
    contour_mocap.register()
    built = datasets.build(dataset, DEFAULT_CACHE, DEFAULT_DATA_ROOT, None)
    reference = resolved_reference(built, None, DEFAULT_DATA_ROOT)
    options = {"joint_targets": joint_targets(built, reference), "solver": "silhouette"}
    silhouette_tracker.track_frame = recorder(original, calls)
    try:
        pipeline.run(built.root, reference, options)
    finally:
        silhouette_tracker.track_frame = original
    model = calls[-1]["model"] if calls else None     # one model for the whole run
    recorded = [{key: value for key, value in call.items() if key != "model"} for call in calls]
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "wb") as file:
        pickle.dump({"dataset": dataset, "model": model, "calls": recorded}, file)
    return {"dataset": dataset, "calls": len(calls), "out": str(out)}


def other_tracker(checkout):
    """The silhouette tracker module of another checkout of this repository, imported under a
    package name of its own so that both run in this process."""
    name = "contour_mocap_other"
    package = types.ModuleType(name)
    package.__path__ = [str(Path(checkout).resolve())]
    sys.modules[name] = package
    return importlib.import_module(f"{name}.core.silhouette_tracker")


def _settings_for(tracker, settings):
    """`settings` as `tracker`'s own settings class (the fields it has; its defaults for the rest)."""
    own = {f.name for f in dataclasses.fields(tracker.SilhouetteTrackerSettings)}
    return tracker.SilhouetteTrackerSettings(**{k: v for k, v in dataclasses.asdict(settings).items() if k in own})


def compare(recording, checkout):
    """CPU seconds of this checkout's and `checkout`'s tracker over the recorded calls, in turns."""
    with open(recording, "rb") as file:
        recorded = pickle.load(file)
    trackers = {"this": silhouette_tracker, "other": other_tracker(checkout)}
    seconds = dict.fromkeys(trackers, 0.0)
    largest = {name: 0.0 for name in ("this_vs_recorded", "other_vs_this")}
    model = recorded["model"]
    for call in recorded["calls"]:
        poses = {}
        for name, tracker in trackers.items():
            settings = _settings_for(tracker, call["settings"])
            start = time.process_time()
            result = tracker.track_frame(model, call["previous"], call["mask"], call["P"], call["subject_frame"],
                                         settings, None, call["pins"])
            seconds[name] += time.process_time() - start
            poses[name] = result.basis
        largest["this_vs_recorded"] = max(largest["this_vs_recorded"], float(np.abs(poses["this"] - call["basis"]).max()))
        largest["other_vs_this"] = max(largest["other_vs_this"], float(np.abs(poses["other"] - poses["this"]).max()))
    count = len(recorded["calls"])
    return {"dataset": recorded["dataset"], "calls": count,
            "cpu_seconds": {k: round(v, 2) for k, v in seconds.items()},
            "fps": {k: round(count / v, 3) for k, v in seconds.items()},
            "speed_up_this_over_other": round(seconds["other"] / seconds["this"], 3),
            "largest_pose_difference": largest}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    recording = commands.add_parser("record", help="record the tracker's calls on a pipeline run")
    recording.add_argument("--dataset", required=True, help="davis:<sequence>, gltf:<file.glb>:<action> or demo")
    recording.add_argument("--out", required=True, type=Path)
    comparing = commands.add_parser("compare", help="replay a recording here and in another checkout")
    comparing.add_argument("recording", type=Path)
    comparing.add_argument("--other", required=True, type=Path, help="another checkout of this repository")
    args = parser.parse_args(argv)
    report = record(args.dataset, args.out) if args.command == "record" else compare(args.recording, args.other)
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
