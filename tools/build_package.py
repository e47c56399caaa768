"""Builds the installable extension zips with Blender's own extension tool (`make package`).

Blender does not ship OpenCV, so each zip bundles the OpenCV wheel pinned in requirements.txt
for its platform; numpy is never bundled (Blender ships it, and OpenCV's wheel would otherwise
pull in a second copy). One zip per platform (`--split-platforms`): the four wheels together are
~215 MB, while an artist needs only the one for their machine.

Steps: download the wheels into a cache (once per platform and version), stage the package
files (tracked and untracked-but-not-ignored files of the repository) with the wheels and a
manifest that lists them, then run `blender_ext.py build` and `validate` on every zip. The
manifest's `[build] paths_exclude_pattern` decides which staged files stay out of the zips.
"""

import argparse
import importlib.util
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import time
import tomllib
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
MANIFEST = "blender_manifest.toml"
WHEEL_DIST = "opencv-contrib-python-headless"
BLENDER_PYTHON = "3.11"  # Blender 4.2 to 5.0 all embed Python 3.11.

# Blender platform -> the pip platform tags its OpenCV wheel may carry (newest first). The macOS
# tags are ceilings: pip also accepts wheels for older macOS versions of the same architecture.
PLATFORM_TAGS = {
    "linux-x64": ("manylinux_2_28_x86_64", "manylinux2014_x86_64"),
    "windows-x64": ("win_amd64",),
    "macos-x64": ("macosx_13_0_x86_64",),
    "macos-arm64": ("macosx_13_0_arm64",),
}
_HOST_NAMES = {("linux", "x86_64"): "linux-x64", ("windows", "amd64"): "windows-x64",
               ("darwin", "x86_64"): "macos-x64", ("darwin", "arm64"): "macos-arm64"}


class BuildError(Exception):
    """A build step failed; the message says which and why."""


def host_platform():
    """The Blender platform name of this machine, if the extension is built for it."""
    key = (platform.system().lower(), platform.machine().lower())
    if key not in _HOST_NAMES:
        raise BuildError(f"no OpenCV wheel is bundled for this machine ({key[0]} {key[1]})")
    return _HOST_NAMES[key]


def pinned_opencv_version(requirements=REPO / "requirements.txt"):
    """The OpenCV version the project develops and tests with: one pin, in requirements.txt."""
    pin = re.search(rf"^{re.escape(WHEEL_DIST)}==(\S+)", requirements.read_text(), re.MULTILINE)
    if pin is None:
        raise BuildError(f"{requirements} has no `{WHEEL_DIST}==<version>` pin")
    return pin.group(1)


def blender_ext_tool():
    """Blender's extension command-line tool, as shipped inside the bpy wheel."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise BuildError("the bpy module is not installed (run `make venv`)")
    bpy_dir = Path(next(iter(spec.submodule_search_locations)))
    found = sorted(bpy_dir.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not found:
        raise BuildError(f"blender_ext.py not found under {bpy_dir}")
    return found[-1]


def cached_wheel(wheel_dir, version):
    """The wheel of `version` already downloaded into `wheel_dir`, or None."""
    prefix = f"{WHEEL_DIST.replace('-', '_')}-{version}-"
    wheels = sorted(wheel_dir.glob(prefix + "*.whl")) if wheel_dir.is_dir() else []
    return wheels[0] if wheels else None


def ensure_wheel(cache_dir, blender_platform, version, offline):
    """The OpenCV wheel for one platform, downloaded from PyPI unless already cached."""
    wheel_dir = cache_dir / blender_platform
    if (wheel := cached_wheel(wheel_dir, version)) is not None:
        return wheel
    if offline:
        raise BuildError(f"--offline: no cached {WHEEL_DIST} {version} wheel in {wheel_dir}")
    command = [sys.executable, "-m", "pip", "download", "--quiet", "--disable-pip-version-check",
               "--no-deps", "--only-binary=:all:", "--implementation", "cp",
               "--python-version", BLENDER_PYTHON, "--dest", str(wheel_dir)]
    for tag in PLATFORM_TAGS[blender_platform]:
        command += ["--platform", tag]
    print(f"downloading {WHEEL_DIST}=={version} for {blender_platform}", flush=True)
    result = subprocess.run(command + [f"{WHEEL_DIST}=={version}"], capture_output=True, text=True)
    if result.returncode != 0 or (wheel := cached_wheel(wheel_dir, version)) is None:
        raise BuildError(f"pip could not download the {blender_platform} wheel:\n{result.stderr}")
    return wheel


def package_files(repo=REPO):
    """Repository-relative paths of the files a build may include: tracked ones and untracked ones
    git does not ignore (work in progress builds too). Deleted-but-tracked files are skipped."""
    result = subprocess.run(
        ["git", "-C", str(repo), "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        capture_output=True, text=True)
    if result.returncode != 0:
        raise BuildError(f"git ls-files failed in {repo}: {result.stderr.strip()}")
    paths = sorted({p for p in result.stdout.split("\0") if p})
    return [p for p in paths if (repo / p).is_file() and p != MANIFEST]


def _toml_list(items):
    """A TOML array of strings (JSON string syntax is valid TOML for these plain names)."""
    return "[" + ", ".join(json.dumps(item) for item in items) + "]"


def manifest_with_wheels(text, platforms, wheels):
    """The manifest text with top-level `platforms` and `wheels` keys inserted before its first
    table (the keys must not sit inside `[build]`)."""
    data = tomllib.loads(text)
    for key in ("platforms", "wheels"):
        if key in data:
            raise BuildError(f"{MANIFEST} must not set `{key}`: the build writes it")
    lines = text.splitlines(keepends=True)
    first_table = next((i for i, line in enumerate(lines) if line.lstrip().startswith("[")),
                       len(lines))
    generated = ["# Written by tools/build_package.py.\n",
                 f"platforms = {_toml_list(platforms)}\n",
                 f"wheels = {_toml_list(wheels)}\n", "\n"]
    result = "".join(lines[:first_table] + generated + lines[first_table:])
    tomllib.loads(result)
    return result


def _link_or_copy(source, target):
    target.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(source, target)
    except OSError:
        shutil.copy2(source, target)


def stage(stage_dir, wheels_by_platform, repo=REPO):
    """Fill `stage_dir` (emptied first) with the package files, the wheels under `wheels/` and
    the wheel-listing manifest."""
    if stage_dir.exists():
        shutil.rmtree(stage_dir)
    for rel in package_files(repo):
        _link_or_copy(repo / rel, stage_dir / rel)
    wheel_paths = []
    for wheel in wheels_by_platform.values():
        _link_or_copy(wheel, stage_dir / "wheels" / wheel.name)
        wheel_paths.append(f"./wheels/{wheel.name}")
    text = manifest_with_wheels((repo / MANIFEST).read_text(), list(wheels_by_platform),
                                wheel_paths)
    (stage_dir / MANIFEST).write_text(text)


def run_tool(tool, *args):
    result = subprocess.run([sys.executable, str(tool), *args], capture_output=True, text=True)
    if result.returncode != 0:
        raise BuildError(f"blender_ext.py {args[0]} failed:\n{result.stdout}{result.stderr}")
    return result.stdout


def build(platforms, output_dir, cache_dir, stage_dir, offline=False):
    """Builds and validates one zip per platform; returns their paths."""
    version = pinned_opencv_version()
    wheels = {name: ensure_wheel(cache_dir, name, version, offline) for name in platforms}
    stage(stage_dir, wheels)
    tool = blender_ext_tool()
    run_tool(tool, "validate", str(stage_dir))
    output_dir.mkdir(parents=True, exist_ok=True)
    manifest = tomllib.loads((REPO / MANIFEST).read_text())
    zips = [output_dir / f"{manifest['id']}-{manifest['version']}-{name.replace('-', '_')}.zip"
            for name in platforms]
    for path in zips:
        path.unlink(missing_ok=True)
    run_tool(tool, "build", "--split-platforms", "--source-dir", str(stage_dir),
             "--output-dir", str(output_dir))
    for path in zips:
        if not path.is_file():
            raise BuildError(f"blender_ext.py build did not write {path}")
        run_tool(tool, "validate", str(path))
    return zips


def parse_platforms(value):
    try:
        names = [host_platform() if name == "host" else name for name in value.split(",") if name]
    except BuildError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    unknown = sorted(set(names) - set(PLATFORM_TAGS))
    if unknown or not names:
        raise argparse.ArgumentTypeError(
            f"unknown platform {', '.join(unknown)}; choose from {', '.join(PLATFORM_TAGS)}, host")
    return list(dict.fromkeys(names))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--platforms", type=parse_platforms, default=list(PLATFORM_TAGS),
                        help="comma-separated Blender platforms, or `host` for this machine "
                             f"(default: all of {', '.join(PLATFORM_TAGS)})")
    parser.add_argument("--output-dir", type=Path, default=REPO / "dist")
    parser.add_argument("--wheel-cache", type=Path, default=REPO / "build" / "wheels",
                        help="downloaded wheels, one folder per platform (reused when present)")
    parser.add_argument("--stage-dir", type=Path, default=REPO / "build" / "stage",
                        help="emptied and refilled with the files the zips are built from")
    parser.add_argument("--offline", action="store_true",
                        help="never download: fail unless every wheel is in the cache")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    try:
        zips = build(args.platforms, args.output_dir, args.wheel_cache, args.stage_dir,
                     offline=args.offline)
    except BuildError as error:
        print(f"build_package: error: {error}", file=sys.stderr)
        return 1
    for path in zips:
        with zipfile.ZipFile(path) as archive:
            count = len(archive.namelist())
        print(f"{path}  {path.stat().st_size / 1e6:.1f} MB, {count} files")
    print(f"built {len(zips)} zip(s) in {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
