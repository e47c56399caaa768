"""The installable zip: Blender's validator accepts the manifest, `tools/build_package.py` builds a
zip holding the package and this machine's OpenCV wheel (no numpy, no dev files), and a fresh
Blender session installs it from disk as an extension, enables it, starts the tracker's second
process from the installed copy, runs its ASF import operator on a CMU skeleton and uninstalls it.

The install runs in a separate bpy process with its own BLENDER_USER_RESOURCES, so it neither
touches the machine's Blender settings nor clashes with the linked `contour_mocap` other tests use.
That process hides the venv's OpenCV, as a real Blender has none: `cv2` must come from the wheel
Blender extracted out of the zip.
"""

import json
import os
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest
from conftest import data_path

REPO = Path(__file__).resolve().parent.parent
BUILD = REPO / "tools" / "build_package.py"
DEV_ONLY = ("tests/", "bench/", "tools/", "docs/", ".ci/", ".git", ".venv/", "build/", "dist/",
            "Makefile", "requirements.txt", "pytest.ini", ".gitignore", "README.md")

sys.path.insert(0, str(REPO / "tools"))
import build_package  # noqa: E402


@pytest.fixture(scope="module")
def host_zip(tmp_path_factory):
    """The zip for this machine, built as `make package` would (the wheel cache is shared with it;
    the first run downloads the wheel from PyPI)."""
    out = tmp_path_factory.mktemp("package")
    result = subprocess.run(
        [sys.executable, str(BUILD), "--platforms", "host", "--output-dir", str(out / "dist"),
         "--stage-dir", str(out / "stage")],
        capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    zips = sorted((out / "dist").glob("*.zip"))
    assert len(zips) == 1, zips
    return zips[0]


def _blender_ext(*args):
    tool = build_package.blender_ext_tool()
    return subprocess.run([sys.executable, str(tool), *args], capture_output=True, text=True)


def test_repository_manifest_passes_blenders_validator():
    result = _blender_ext("validate", str(REPO))
    assert result.returncode == 0, result.stdout + result.stderr
    manifest = tomllib.loads((REPO / "blender_manifest.toml").read_text())
    assert (manifest["id"], manifest["name"]) == ("contour_mocap", "Contour Mocap")
    assert manifest["blender_version_min"] == "4.2.0"


def test_built_zip_passes_blenders_validator(host_zip):
    result = _blender_ext("validate", str(host_zip))
    assert result.returncode == 0, result.stdout + result.stderr


def test_zip_holds_the_package_and_only_this_platforms_opencv_wheel(host_zip):
    names = zipfile.ZipFile(host_zip).namelist()
    dev = [n for n in names if n.startswith(DEV_ONLY) or "__pycache__" in n or n.endswith(".pyc")]
    assert not dev, f"development files in the zip: {dev}"
    assert not [n for n in names if "numpy" in n.lower()], "numpy must not be bundled"

    version = build_package.pinned_opencv_version()
    wheels = [n for n in names if n.endswith(".whl")]
    assert len(wheels) == 1, wheels
    assert wheels[0].startswith(f"wheels/opencv_contrib_python_headless-{version}-")
    host = build_package.host_platform()
    manifest = tomllib.loads(zipfile.ZipFile(host_zip).read("blender_manifest.toml").decode())
    assert manifest["build"]["generated"] == {"platforms": [host], "wheels": ["./" + wheels[0]]}

    # Every tracked source file of the package made it in (nothing lost to the exclusions).
    tracked = subprocess.run(["git", "-C", str(REPO), "ls-files"], capture_output=True,
                             text=True, check=True).stdout.split()
    package_sources = {p for p in tracked if p.endswith(".py") and not p.startswith(DEV_ONLY)}
    assert {"__init__.py", "registration.py", "cli.py"} <= package_sources
    assert package_sources <= set(names), sorted(package_sources - set(names))


INSTALL_AND_RUN = r'''
import importlib, importlib.machinery, json, pkgutil, sys
from pathlib import Path

VENV_SITE = {str(Path(p).resolve()) for p in sys.path if p.endswith("site-packages")}


class HideVenvOpenCV:
    """Blender has no OpenCV: `cv2` may only come from folders other than the venv's."""

    def find_spec(self, name, path=None, target=None):
        if name != "cv2":
            return None
        elsewhere = [p for p in sys.path if str(Path(p or ".").resolve()) not in VENV_SITE]
        spec = importlib.machinery.PathFinder.find_spec(name, elsewhere)
        if spec is None:
            raise ModuleNotFoundError("No module named 'cv2'", name=name)
        return spec


sys.meta_path.insert(0, HideVenvOpenCV())
import bpy

facts = {"extensions_dir": bpy.utils.user_resource("EXTENSIONS")}
try:
    import cv2
    facts["cv2_before_install"] = cv2.__file__
except ModuleNotFoundError:
    facts["cv2_before_install"] = None

facts["install"] = sorted(bpy.ops.extensions.package_install_files(
    filepath=sys.argv[1], repo="user_default", enable_on_install=True))
module_name = "bl_ext.user_default.contour_mocap"
facts["enabled"] = module_name in bpy.context.preferences.addons
package = sys.modules[module_name]
facts["package_file"] = package.__file__
facts["submodules"] = sorted(
    info.name for info in pkgutil.walk_packages(package.__path__, module_name + "."))
for name in facts["submodules"]:  # every module of the zip imports from the installed copy
    importlib.import_module(name)

import cv2, numpy
facts["cv2_file"] = cv2.__file__
facts["numpy_file"] = numpy.__file__
square = numpy.zeros((20, 20), numpy.uint8)
square[5:15, 5:15] = 255
contours, _ = cv2.findContours(square, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
facts["contour_area"] = float(cv2.contourArea(contours[0]))

# the tracker's second process loads the installed copy under its extension name
second_process = importlib.import_module(module_name + ".core.second_process")
rotations = importlib.import_module(module_name + ".core.rotations")
helper = second_process.start().ready()
facts["second_process"] = [second_process.PACKAGE, helper.submit(rotations.euler_to_matrix, [[0.0, 0.0, 1.0]], "XYZ")
                           .value().round(3).tolist()]
helper.close()

facts["import_asf"] = sorted(bpy.ops.contour_mocap.import_asf(filepath=sys.argv[2]))
facts["operator_module"] = bpy.types.CONTOUR_MOCAP_OT_import_asf.__module__
armatures = [obj for obj in bpy.data.objects if obj.type == "ARMATURE"]
facts["armature_bones"] = [sorted(bone.name for bone in obj.data.bones) for obj in armatures]
facts["linked_package_imported"] = "contour_mocap" in sys.modules

repo_index = [repo.module for repo in bpy.context.preferences.extensions.repos].index("user_default")
facts["uninstall"] = sorted(bpy.ops.extensions.package_uninstall(
    repo_index=repo_index, pkg_id="contour_mocap"))
facts["enabled_after_uninstall"] = module_name in bpy.context.preferences.addons
site = Path(cv2.__file__).parent.parent
facts["wheel_site_after_uninstall"] = sorted(p.name for p in site.iterdir()) if site.exists() else []
print("FACTS " + json.dumps(facts))
'''


def _asf_bone_names(path):
    """Bone names straight from the file's :bonedata section (independent of our parser)."""
    names, in_bonedata = [], False
    for line in path.read_text().splitlines():
        if line.startswith(":"):
            in_bonedata = line.split()[0] == ":bonedata"
        elif in_bonedata and line.split()[:1] == ["name"]:
            names.append(line.split()[1])
    return names


def test_zip_installs_as_an_extension_its_operator_and_bundled_opencv_run(host_zip, tmp_path):
    asf = data_path("acclaim_asf_amc", "cmu_subject01", "01.asf")
    script = tmp_path / "install_and_run.py"
    script.write_text(INSTALL_AND_RUN)
    resources = tmp_path / "blender_user"
    env = {**os.environ, "BLENDER_USER_RESOURCES": str(resources)}
    result = subprocess.run([sys.executable, str(script), str(host_zip), str(asf)],
                            capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600)
    lines = [line for line in result.stdout.splitlines() if line.startswith("FACTS ")]
    assert result.returncode == 0 and lines, result.stdout + result.stderr
    facts = json.loads(lines[0][len("FACTS "):])

    extensions = resources / "extensions"
    assert Path(facts["extensions_dir"]).resolve() == extensions.resolve()
    assert facts["cv2_before_install"] is None, "the venv's OpenCV was not hidden"
    assert facts["install"] == ["FINISHED"]
    assert facts["enabled"]
    installed = extensions / "user_default" / "contour_mocap"
    assert Path(facts["package_file"]).resolve() == (installed / "__init__.py").resolve()
    assert "bl_ext.user_default.contour_mocap.registration" in facts["submodules"]
    assert not facts["linked_package_imported"], "the installed copy must be self-contained"

    # The tracker's second process runs the installed copy's functions under Blender's name.
    assert facts["second_process"] == ["bl_ext.user_default.contour_mocap",
                                       [[[0.54, -0.841, 0.0], [0.841, 0.54, 0.0], [0.0, 0.0, 1.0]]]]

    # The installed extension's own operator runs: the CMU skeleton becomes one armature.
    assert facts["import_asf"] == ["FINISHED"]
    assert facts["operator_module"] == "bl_ext.user_default.contour_mocap.operators.io_formats"
    expected_bones = sorted(["root", *_asf_bone_names(asf)])
    assert len(expected_bones) == 31
    assert facts["armature_bones"] == [expected_bones]

    # OpenCV came from the wheel Blender extracted into its extensions site-packages; numpy is
    # Blender's own (here: the bpy module's environment), not bundled.
    wheel_site = extensions / ".local" / "lib" / "python3.11" / "site-packages"
    assert Path(facts["cv2_file"]).resolve().is_relative_to(wheel_site.resolve())
    assert not Path(facts["numpy_file"]).resolve().is_relative_to(extensions.resolve())
    assert not list(wheel_site.glob("numpy*"))
    assert facts["contour_area"] == 81.0  # a 10x10 square's outline through pixel centres

    # Uninstalling disables it and removes the unpacked wheel and the package.
    assert facts["uninstall"] == ["FINISHED"]
    assert not facts["enabled_after_uninstall"]
    assert facts["wheel_site_after_uninstall"] == []
    assert not installed.exists()
