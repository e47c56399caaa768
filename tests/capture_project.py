"""A small, self-contained capture project for the reliability tests, built once per session.

The demo dataset (12 frames, 320x180) is rendered into the project folder, the capture scene is
built through the operators (bench/capture_scene.py: known camera, default dog, segmented), and
the .blend's paths are made relative, as Blender's file browser stores them, so a copy of the
folder anywhere is a working project. Each test opens its own copy.
"""

import shutil

import pytest

import conftest
from conftest import ensure_registered

BLEND = "capture.blend"




@pytest.fixture(scope="session")
def capture_template(tmp_path_factory):
    import bpy
    from contour_mocap.bench import capture_scene, datasets

    ensure_registered()
    folder = tmp_path_factory.mktemp("capture_template")
    dataset = datasets.build("demo", folder / "footage", conftest.DATA, frames=12, size=(320, 180))
    capture_scene.build(dataset.root, folder / BLEND)
    bpy.ops.file.make_paths_relative()
    bpy.ops.wm.save_mainfile()
    return folder


def open_copy(template, destination):
    """Copy the project folder to `destination` and open its .blend there."""
    import bpy

    shutil.copytree(template, destination)
    bpy.ops.wm.open_mainfile(filepath=str(destination / BLEND))
    return destination


@pytest.fixture
def project(capture_template, tmp_path):
    """The capture project, copied and open; its reference armature active."""
    import bpy

    ensure_registered()
    folder = open_copy(capture_template, tmp_path / "project")
    armature = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    bpy.context.view_layer.objects.active = armature
    return folder
