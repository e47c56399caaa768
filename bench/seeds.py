"""The benchmark's scores over several segmentation seeds: how far a row moves by chance.

    .venv/bin/python -m bench.seeds --dataset gltf:Fox.glb:Walk demo [--seeds 3] [-- --no-depth ...]

A pipeline run is chaotic: masks a few pixels apart move the fit, and every frame after it, so
one run of a clip cannot show a change of a few hundredths (docs/benchmarks.md). This runs
`bench.run` once per seed of Segment Subject (its default first, which is the benchmark table's
run, then 1, 2, ...), each in its own process, with the arguments after `--` passed on (a
tracker, `--no-depth`, ...), and prints the mean and range of each score per dataset as a table.
"""

import argparse
import sys
from pathlib import Path

from contour_mocap.core.segment import SegmentSettings
from .run_all import REPO, field, out_file, run_one

SCORES = (("segmentation.iou_mean", "seg J"), ("tracking.silhouette_iou_mean", "track IoU"),
          ("tracking.pck_0.1", "PCK@0.1"), ("tracking.pck_0.2", "PCK@0.2"), ("tracking.fps", "track fps"))


def seeds(count):
    """The operator's default seed, then 1, 2, ...: `count` in all."""
    return [SegmentSettings().seed] + list(range(1, count))


def spread(values):
    """'mean (min-max)' of the numbers in `values` ('-' when there are none)."""
    values = [v for v in values if v is not None]
    if not values:
        return "-"
    mean = sum(values) / len(values)
    return f"{mean:.3f} ({min(values):.3f}-{max(values):.3f})"


def table(runs):
    """Markdown rows, one per dataset, from {dataset: [result per seed]}; failed runs are
    counted and left out of the figures."""
    lines = ["| dataset | runs | " + " | ".join(title for _, title in SCORES) + " |",
             "|" + "---|" * (len(SCORES) + 2)]
    for dataset, results in runs.items():
        good = [r for r in results if "error" not in r]
        errors = [r["error"] for r in results if "error" in r]
        count = f"{len(good)}" + (f" ({len(errors)} failed: {errors[0]})" if errors else "")
        lines.append(f"| {dataset} | {count} | " + " | ".join(spread(field(r, key) for r in good)
                                                               for key, _ in SCORES) + " |")
    return lines


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    passed = argv[argv.index("--") + 1:] if "--" in argv else []
    own = argv[:argv.index("--")] if "--" in argv else argv
    parser = argparse.ArgumentParser(prog="bench.seeds", description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", nargs="+", required=True)
    parser.add_argument("--seeds", type=int, default=3, help="runs per dataset (at least 1)")
    parser.add_argument("--out-dir", type=Path, default=REPO / "bench_out" / "seeds")
    args = parser.parse_args(own)
    if args.seeds < 1:
        parser.error("--seeds must be at least 1")
    label, chosen = " ".join(passed), seeds(args.seeds)
    runs = {}
    for dataset in args.dataset:
        runs[dataset] = []
        for seed in chosen:
            out = out_file(args.out_dir, dataset, f"{label} seed {seed}".strip())
            runs[dataset].append(run_one(dataset, out, None, label, passed + ["--seg-seed", str(seed)]))
    print(f"segmentation seeds {', '.join(map(str, chosen))}; bench.run arguments: {label or '(none)'}")
    print("\n".join(table(runs)))
    return 0 if all("error" not in r for results in runs.values() for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
