"""`make bench`: the standard benchmark set, each run in its own process (clean timings and peak
memory), results written as JSON to bench_out/ and as the table in docs/benchmarks.md.

    .venv/bin/python -m bench.run_all [--frames N] [--only davis:dog demo ...]

Every dataset runs once per tracker (bench.pipeline.SOLVERS), so the paper's tracker and the
alternatives sit side by side in one table, and once more with the silhouette tracker's
Nearer / Farther option off (the default has it on; the row shows what it buys). Real footage
(DAVIS) is also tracked with another dog's rig as the reference model (OTHER_MODELS): the
default dog is not the filmed dog's shape, and the row shows how much of the silhouette gap
that accounts for.
"""

import argparse
import datetime
import importlib
import json
import os
import platform
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
TUNED = ("davis:dog", "davis:dog-agility", "gltf:Husky.glb:Walk", "gltf:Fox.glb:Walk", "demo")
# Clips no setting was chosen on (added in the seventh session): how the trackers generalize.
HELD_OUT = ("gltf:Husky.glb:Gallop", "gltf:Horse.glb:Walk", "gltf:ShibaInu.glb:Walk", "gltf:Horse.glb:Gallop")
STANDARD = TUNED + HELD_OUT
# thin-legged subjects, also segmented at a finer working scale (docs/segmentation.md,
# "Working scale and thin legs")
FINE_SEGMENTATION, FINE_SCALE = ("gltf:Horse.glb:Walk", "gltf:Horse.glb:Gallop"), 0.5
OTHER_MODELS = ("Husky.glb",)       # reference rigs also tried on real footage
DOC = REPO / "docs" / "benchmarks.md"
BEGIN, END = "<!-- bench:results -->", "<!-- /bench:results -->"
COLUMNS = (("dataset", "dataset"), ("solver", "solver"), ("frames", "frames"),
           ("segmentation.iou_mean", "seg J"), ("segmentation.fps", "seg fps"),
           ("tracking.silhouette_iou_mean", "track IoU"), ("tracking.pck_0.1", "PCK@0.1"),
           ("tracking.pck_0.2", "PCK@0.2"), ("tracking.angle_error_deg", "angle err (deg)"),
           ("tracking.fps", "track fps"), ("total_seconds", "total s"), ("peak_rss_mb", "peak RSS MB"))


def variants(dataset):
    """(label, bench.run arguments) per row of a dataset: each tracker, then the silhouette
    tracker without Nearer / Farther, on the ground-truth masks (what the masks cost it), on
    FINE_SEGMENTATION's clips segmented at FINE_SCALE, then (real footage only: synthetic sets
    are tracked with the rig that was filmed) with each of OTHER_MODELS as the reference."""
    try:
        pipeline = importlib.import_module("contour_mocap.bench.pipeline")
    except ModuleNotFoundError:
        return [(None, [])]
    rows = [(solver, ["--solver", solver]) for solver in getattr(pipeline, "SOLVERS", [])]
    if "silhouette" in getattr(pipeline, "SOLVERS", []):
        rows.append(("silhouette, no depth", ["--solver", "silhouette", "--no-depth"]))
        rows.append(("silhouette, true masks", ["--solver", "silhouette", "--true-masks"]))
        if dataset in FINE_SEGMENTATION:
            rows.append((f"silhouette, segmentation at {FINE_SCALE}", ["--solver", "silhouette",
                                                                       "--seg-scale", str(FINE_SCALE)]))
        if dataset.startswith("davis:"):
            rows += [(f"silhouette, {rig} model", ["--solver", "silhouette", "--reference", rig])
                     for rig in OTHER_MODELS]
    return rows or [(None, [])]


def out_file(out_dir, dataset, label):
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", dataset) + (f"__{re.sub(r'[^A-Za-z0-9]+', '_', label)}" if label else "")
    return out_dir / f"{stem}.json"


def command(dataset, out, frames, arguments):
    cmd = ["tools/contour-mocap", "bench", "--dataset", dataset, "--out", str(out)]
    if frames:
        cmd += ["--frames", str(frames)]
    return cmd + list(arguments)


def run_one(dataset, out, frames, label, arguments):
    """Run one benchmark in a fresh process; its JSON (its row labelled), or {'dataset', 'error'}."""
    cmd = [sys.executable, "-m", "contour_mocap.bench.run"] + command(dataset, out, frames, arguments)[2:]
    print("bench:", " ".join(command(dataset, out, frames, arguments)), flush=True)
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    if done.returncode == 0 and out.is_file():
        return {**json.loads(out.read_text()), "solver": label}
    lines = [line for line in done.stderr.splitlines() if line.strip() and "EGL" not in line]
    return {"dataset": dataset, "solver": label, "error": lines[-1] if lines else f"exit {done.returncode}"}


def field(result, dotted):
    value = result
    for part in dotted.split(".", 1):   # "tracking.pck_0.1": section, then key
        if not isinstance(value, dict) or part not in value:
            return None
        value = value[part]
    return value


def cell(value):
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3f}" if abs(value) < 10 else f"{value:.1f}"
    return str(value)


def table(results):
    lines = ["| " + " | ".join(title for _, title in COLUMNS) + " |",
             "|" + "---|" * len(COLUMNS)]
    for result in results:
        if "error" in result:
            lines.append(f"| {result['dataset']} | {result.get('solver') or '-'} | failed: {result['error']} |")
        else:
            lines.append("| " + " | ".join(cell(field(result, key)) for key, _ in COLUMNS) + " |")
    return lines


def machine():
    model = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return f"{cores} cores (nproc), {model}, {platform.system()} {platform.release()}, Python {platform.python_version()}"


def results_section(results, commands):
    date = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    return "\n".join([BEGIN, f"Run on {date}; machine: {machine()}.", "", *table(results), "",
                      "Commands (from the repository root):", "", "```",
                      *(" ".join(c) for c in commands), "```", END])


def write_doc(section, doc=DOC):
    text = doc.read_text() if doc.is_file() else "# Benchmarks\n\n## Results\n\n"
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        text = head + section + rest.split(END, 1)[1]
    else:
        text = text.rstrip("\n") + "\n\n" + section + "\n"
    doc.write_text(text)


def main(argv=None):
    parser = argparse.ArgumentParser(prog="bench.run_all", description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, help="frames per dataset (default: each dataset's own)")
    parser.add_argument("--only", nargs="+", default=list(STANDARD), help="datasets to run")
    parser.add_argument("--out-dir", type=Path, default=REPO / "bench_out")
    parser.add_argument("--doc", type=Path, default=DOC)
    args = parser.parse_args(argv)
    results, commands = [], []
    for dataset in args.only:
        for label, arguments in variants(dataset):
            out = out_file(args.out_dir, dataset, label)
            commands.append(command(dataset, out.relative_to(REPO) if out.is_relative_to(REPO) else out,
                                    args.frames, arguments))
            results.append(run_one(dataset, out, args.frames, label, arguments))
            print(json.dumps(results[-1]), flush=True)
    write_doc(results_section(results, commands), args.doc)
    print(f"bench: wrote {args.doc}")
    return 0 if all("error" not in r for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
